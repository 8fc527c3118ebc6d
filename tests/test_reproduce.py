"""`swarmdeck reproduce` on a tiny budget: the report's tables, verdicts and pictures."""

from pathlib import Path

import pytest

from swarmdeck.reproduce import main


def test_tiny_reproduction_writes_the_report(tmp_path: Path) -> None:
    report = tmp_path / "docs" / "results.md"
    (tmp_path / "docs" / "results-other.md").parent.mkdir(parents=True)
    (tmp_path / "docs" / "results-other.md").write_text("# another report\n")
    code = main(
        [
            "--scenarios",
            "3a2o",
            "--seeds",
            "0",
            "1",
            "--episodes",
            "2",
            "--eval-episodes",
            "2",
            "--methods",
            "maddpg",
            "cmd-maddpg",
            "--set",
            "max_steps=10",
            "--out",
            str(tmp_path / "runs"),
            "--report",
            str(report),
        ]
    )
    assert code == 0
    text = report.read_text()
    for row in (
        "| maddpg |",
        "| cmd-maddpg |",
        "| classical (full information) |",
        "| classical (incomplete information) |",
    ):
        assert row in text
    assert "maddpg+local |" not in text  # only the methods asked for
    assert "--set max_steps=10" in text
    assert "[results-other.md](results-other.md)" in text
    assert "cmd-maddpg does" in text  # computed verdicts
    assert "than maddpg" in text
    for image in ("3a2o-tec.png", "3a2o-reward.png", "3a2o-trajectories-cmd-maddpg.png"):
        assert (tmp_path / "docs" / "img" / image).stat().st_size > 1000


def test_a_bad_environment_field_is_refused_before_training(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="n_uavs"):
        main(
            [
                "--set",
                "n_uavs=0",
                "--out",
                str(tmp_path / "runs"),
                "--report",
                str(tmp_path / "r.md"),
            ]
        )
    assert not (tmp_path / "runs").exists()
