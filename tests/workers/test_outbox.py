"""The outbox: reports of at most N points or T seconds, checkpoints behind their points."""

from pathlib import Path

from workers.outbox import CheckpointUpload, Outbox, Report


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def steps(item: object) -> list[int]:
    assert isinstance(item, Report)
    return [point["step"] for point in item.points]


def test_a_report_is_sealed_when_it_is_full() -> None:
    box = Outbox(max_points=3, max_age_s=60.0, clock=Clock())
    for step in range(7):
        box.add_point(step, {"reward": float(step)})
    assert steps(box.take(0)) == [0, 1, 2]
    assert steps(box.take(0)) == [3, 4, 5]
    assert box.take(0) is None  # step 6 waits for more points or its age
    box.close()
    assert steps(box.take(0)) == [6]
    assert box.drained


def test_a_report_is_sealed_when_it_is_old_enough() -> None:
    clock = Clock()
    box = Outbox(max_points=500, max_age_s=0.5, clock=clock)
    box.add_point(0, {"reward": 1.0})
    clock.now = 0.4
    assert box.take(0) is None
    clock.now = 0.5
    assert steps(box.take(0)) == [0]


def test_a_checkpoint_waits_behind_the_points_before_it(tmp_path: Path) -> None:
    box = Outbox(max_points=500, max_age_s=60.0, clock=Clock())
    box.add_point(0, {"reward": 1.0})
    box.add_point(1, {"reward": 1.0})
    box.add_checkpoint(2, tmp_path / "c2.pt")
    box.add_point(2, {"reward": 1.0})
    assert steps(box.take(0)) == [0, 1]
    assert box.take(0) == CheckpointUpload(2, tmp_path / "c2.pt")
    assert box.take(0) is None


def test_a_waiting_checkpoint_is_superseded_by_a_newer_one(tmp_path: Path) -> None:
    old, new = tmp_path / "c2.pt", tmp_path / "c4.pt"
    old.write_bytes(b"2")
    new.write_bytes(b"4")
    box = Outbox(max_points=500, max_age_s=60.0, clock=Clock())
    box.add_point(0, {"reward": 1.0})
    box.add_checkpoint(2, old)
    box.add_point(2, {"reward": 1.0})
    box.add_checkpoint(4, new)
    assert not old.exists()
    assert steps(box.take(0)) == [0]
    assert steps(box.take(0)) == [2]
    assert box.take(0) == CheckpointUpload(4, new)


def test_a_report_carries_one_trajectory_at_most() -> None:
    box = Outbox(max_points=500, max_age_s=60.0, clock=Clock())
    box.add_point(0, {"reward": 1.0})
    box.add_trajectory(0, [{"t": 0}])
    box.add_point(1, {"reward": 1.0})
    box.add_trajectory(1, [{"t": 0}])
    box.close()
    first, second = box.take(0), box.take(0)
    assert isinstance(first, Report)
    assert isinstance(second, Report)
    assert (steps(first), [t["episode"] for t in first.frames]) == ([0, 1], [0])
    assert (steps(second), [t["episode"] for t in second.frames]) == ([], [1])


def test_drop_all_forgets_points_and_deletes_checkpoint_files(tmp_path: Path) -> None:
    path = tmp_path / "c2.pt"
    path.write_bytes(b"2")
    box = Outbox(max_points=2, max_age_s=60.0, clock=Clock())
    for step in range(3):
        box.add_point(step, {"reward": 1.0})
    box.add_checkpoint(3, path)
    assert box.drop_all() == 3
    assert not path.exists()
    assert box.drained
