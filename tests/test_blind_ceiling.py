"""benchmarks/blind_ceiling.py: where a straight line from the spawn leaves each path."""

from __future__ import annotations

import json
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent / "benchmarks"))
import blind_ceiling  # noqa: E402
from conftest import assert_benchmark_usage_error, first_as_script  # noqa: E402

from mjx_biped import terrain  # noqa: E402


def test_straight_corridors_have_no_ceiling() -> None:
    grid = terrain.build_grid("stairs", 1, 2, 0, layout="eval", levels=[10])
    pct = [blind_ceiling.straight_line_pct(grid, 0, v) for v in range(2)]
    assert pct == pytest.approx([100.0, 100.0])


def test_flat_d10_stops_a_straight_walker_at_the_first_bend() -> None:
    """Run-up ~1.5 m, then a 120 deg bend of radius 0.75 m on a 0.9 m path: the line leaves
    it about 0.9 m into the bend, ~2.3 m of a ~20.7 m path."""
    grid = terrain.build_grid("flat", 1, 4, 0, layout="eval", levels=[10])
    for v in range(4):
        pct = blind_ceiling.straight_line_pct(grid, 0, v)
        first_bend = 100.0 * 1.4 / float(grid.path_length[0, v])
        assert first_bend < pct < 13.0


def test_writes_rows(tmp_path) -> None:
    out = tmp_path / "rows.json"
    assert blind_ceiling.main(["--difficulty", "10", "--layout", "train", "--variants", "2",
                               "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["layout"], r["difficulty"], len(r["pct"])) for r in rows] == [("train", 10, 2)]
    assert 25.0 < rows[0]["mean_pct"] < 40.0


BAD_INPUT = [
    (["--difficulty", "13"], ["difficulty", "1..12"]),
    (["--variants", "0"], ["variants"]),
]


@pytest.mark.parametrize("args, words, as_script", first_as_script(BAD_INPUT))
def test_bad_input_is_a_usage_error(tmp_path, args, words, as_script, capsys) -> None:
    out = tmp_path / "x.json"
    assert_benchmark_usage_error("blind_ceiling.py", args + ["--json", str(out)], words, [out],
                                 None if as_script else capsys)
