"""The 95 % interval every report, evaluation and summary gives: Student's t over the sample."""

import itertools
import math
import re
from pathlib import Path

import pytest

from swarmdeck.evaluate import T975, Z975, format_interval, interval, t975

ROOT = Path(__file__).resolve().parents[1]


def test_two_seeds_get_the_t_quantile_of_one_degree_of_freedom_not_the_normal_one() -> None:
    figure = interval([0.949, 0.666])
    se = abs(0.949 - 0.666) / 2  # the sample sd over sqrt(2)
    assert figure["mean"] == pytest.approx(0.8075)
    assert figure["ci95"] == pytest.approx(12.706 * se)
    assert figure["n"] == 2
    assert format_interval(figure) == "0.807 ± 1.798"


def test_five_values_use_four_degrees_of_freedom() -> None:
    values = [1.0, 2.0, 3.0, 4.0, 5.0]
    sd = math.sqrt(sum((v - 3.0) ** 2 for v in values) / 4)
    assert interval(values)["ci95"] == pytest.approx(2.776 * sd / math.sqrt(5))


def test_one_value_has_no_interval_and_shows_none() -> None:
    figure = interval([0.5])
    assert figure == {"mean": 0.5, "ci95": 0.0, "n": 1}
    assert format_interval(figure) == "0.500"


@pytest.mark.parametrize(
    ("df", "exact"),
    # Student's t_0.975 to five places (standard tables).
    [(1, 12.706), (4, 2.776), (30, 2.042), (31, 2.03951), (40, 2.02108), (60, 2.00030),
     (120, 1.97993), (199, 1.97196), (1000, 1.96234)],
)  # fmt: skip
def test_the_quantile_matches_the_tables(df: int, exact: float) -> None:
    assert t975(df) == pytest.approx(exact, abs=2e-5)


def test_the_quantile_falls_towards_the_normal_one_as_the_sample_grows() -> None:
    quantiles = [t975(df) for df in range(1, 2000)]
    assert all(a > b for a, b in itertools.pairwise(quantiles))
    assert 0 < quantiles[-1] - Z975 < 2e-3  # t_0.975(1999) = 1.96115
    with pytest.raises(ValueError, match="df: expected integer >= 1"):
        t975(0)


def test_the_dashboard_draws_its_seed_bands_with_the_same_table() -> None:
    source = (ROOT / "frontend/src/data/transforms.ts").read_text()
    block = re.search(r"const T975 = \[([^\]]*)\]", source)
    assert block is not None
    dashboard = [float(x) for x in block.group(1).replace("\n", " ").split(",") if x.strip()]
    assert dashboard == pytest.approx(list(T975), abs=1e-9)
