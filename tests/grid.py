"""What the tests of `swarmdeck reproduce` share: a tiny budget, and a grid's arguments with
its checkpoints and report in a temporary folder."""

from pathlib import Path

TINY = ["--episodes", "2", "--eval-episodes", "2", "--set", "max_steps=10"]


def grid_args(tmp_path: Path, *extra: str) -> list[str]:
    """``extra`` and the tiny budget, training under tmp_path/runs and reporting to
    tmp_path/docs/results.md."""
    return [
        *extra,
        *TINY,
        "--out",
        str(tmp_path / "runs"),
        "--report",
        str(tmp_path / "docs" / "results.md"),
    ]
