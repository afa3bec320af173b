"""Terrain tiles: artifact sizes, counts and layout measured from the generated heights."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from mjx_biped import terrain as T

CELL = T.CELL
# SPEC end values (d1, d10), written out here so the generator's own table is under test.
SPEC = {
    "gaps": (0.10, 1.00),
    "hurdles": (0.13, 0.38),
    "stairs": (0.017, 0.17),
    "steps": (0.04, 0.40),
    "flat_deg": (20.0, 120.0),
    "flat_width": (1.1, 0.9),
}
LEVELS = (1, 10, 12)
LAYOUTS = (("train", 2), ("eval", 7))
SEEDS = (0, 1)


def spec(name: str, d: int) -> float:
    lo, hi = SPEC[name]
    return lo + (hi - lo) * (d - 1) / 9


@functools.lru_cache(maxsize=None)
def sample(kind: str, d: int, seed: int, layout: str = "train") -> T.TerrainSample:
    # Cached: several tests measure the same tiles, and eval tiles take tens of ms each.
    return T.generate(kind, d, seed, layout)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of each run of True in a 1-D mask."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2])]


def centre_profile(s: T.TerrainSample) -> tuple[np.ndarray, int]:
    """Heights along the straight centreline from its first to its last surface sample, and
    the x index of that first sample."""
    row = s.heights[:, round(s.spawn[1] / CELL)]
    surf = np.flatnonzero(row > T.PIT_DEPTH)
    return row[surf[0] : surf[-1] + 1], int(surf[0])


def corridor_band(s: T.TerrainSample) -> slice:
    """The y-samples of the straight corridor, read from the heights at the spawn."""
    col = s.heights[round(s.spawn[0] / CELL)]
    ((start, n),) = runs(col > T.PIT_DEPTH)
    return slice(start, start + n)


def test_difficulty_tables_follow_spec() -> None:
    assert T.TERRAINS == ("flat", "gaps", "hurdles", "stairs", "steps")
    assert [k.value for k in T.TerrainKind] == list(T.TERRAINS)
    for d in range(1, 13):
        for kind in ("gaps", "hurdles", "stairs", "steps"):
            assert T.artifact_size(kind, d) == pytest.approx(spec(kind, d))
        assert T.flat_curve_deg(d) == pytest.approx(spec("flat_deg", d))
        assert T.artifact_size("flat", d) == pytest.approx(spec("flat_deg", d))
        assert T.flat_path_width(d) == pytest.approx(spec("flat_width", d))
    # d12 is ~20 % beyond d10 on the same spacing.
    assert T.artifact_size("gaps", 12) == pytest.approx(1.2)
    assert T.flat_curve_deg(12) == pytest.approx(120 + 200 / 9)


@pytest.mark.parametrize("layout,n_art", LAYOUTS)
@pytest.mark.parametrize("d", LEVELS)
def test_gaps(d: int, layout: str, n_art: int) -> None:
    for seed in SEEDS:
        s = sample("gaps", d, seed, layout)
        prof, i0 = centre_profile(s)
        holes = runs(prof == T.PIT_DEPTH)
        assert len(holes) == n_art
        for a, n in holes:
            assert abs(n * CELL - spec("gaps", d)) <= CELL + 1e-9
            # The hole spans the whole corridor, and the corridor is level ground elsewhere.
            assert np.all(s.heights[i0 + a : i0 + a + n, corridor_band(s)] == T.PIT_DEPTH)
        assert set(np.unique(prof)) == {0.0, T.PIT_DEPTH}


@pytest.mark.parametrize("layout,n_art", LAYOUTS)
@pytest.mark.parametrize("d", LEVELS)
def test_hurdles(d: int, layout: str, n_art: int) -> None:
    for seed in SEEDS:
        s = sample("hurdles", d, seed, layout)
        prof, i0 = centre_profile(s)
        assert np.all(prof >= 0.0)  # no holes
        bars = runs(prof > 0.005)
        assert len(bars) == n_art
        for a, n in bars:
            assert 0.06 - 1e-9 <= n * CELL <= 0.10 + 1e-9
            # Flat-topped at the hurdle height right across the corridor.
            bar = s.heights[i0 + a : i0 + a + n, corridor_band(s)]
            assert np.allclose(bar, spec("hurdles", d), atol=1e-5)


@pytest.mark.parametrize("layout,n_art", LAYOUTS)
@pytest.mark.parametrize("d", LEVELS)
def test_stairs(d: int, layout: str, n_art: int) -> None:
    riser = spec("stairs", d)
    for seed in SEEDS:
        s = sample("stairs", d, seed, layout)
        prof, _ = centre_profile(s)
        assert prof.min() >= 0.0  # never a hole, never below base level
        assert prof[0] == 0.0
        steps = np.diff(prof.astype(np.float64))
        at = np.flatnonzero(np.abs(steps) > 1e-6)
        assert np.allclose(np.abs(steps[at]), riser, atol=1e-5)
        # A flight is a run of same-sign risers one tread apart; landings are longer.
        flights: list[list[int]] = [[at[0]]]
        for i in at[1:]:
            same = np.sign(steps[i]) == np.sign(steps[flights[-1][-1]])
            if same and (i - flights[-1][-1]) * CELL <= T.TREAD + CELL:
                flights[-1].append(i)
            else:
                flights.append([i])
        assert len(flights) == n_art
        for k, f in enumerate(flights):
            assert 5 <= len(f) <= 8
            assert np.all(np.sign(steps[f]) == (1 if k % 2 == 0 else -1))  # up, down, up...
            assert np.allclose(np.diff(f) * CELL, T.TREAD, atol=CELL)


@pytest.mark.parametrize("layout,n_art", LAYOUTS)
@pytest.mark.parametrize("d", LEVELS)
def test_steps(d: int, layout: str, n_art: int) -> None:
    for seed in SEEDS:
        s = sample("steps", d, seed, layout)
        band = corridor_band(s)
        footing = (s.heights[:, band] > T.PIT_DEPTH).any(axis=1)
        pieces = runs(footing)
        gaps = [b[0] - (a[0] + a[1]) for a, b in zip(pieces[:-1], pieces[1:])]
        for g in gaps:
            assert abs(g * CELL - spec("steps", d)) <= CELL + 1e-9
        is_stone = [abs(n * CELL - 0.30) <= CELL for _, n in pieces]
        assert not is_stone[0] and not is_stone[-1]  # run-up and run-out platforms
        stone_runs = [n for st, n in runs(np.array(is_stone)) if st > 0]
        assert len(stone_runs) == n_art
        assert all(5 <= n <= 8 for n in stone_runs)
        # Lateral component: stones alternate sides of the centreline by 3..15 cm.
        yc = s.spawn[1]
        offsets = []
        for (a, n), stone in zip(pieces, is_stone):
            if stone:
                col = s.heights[a + n // 2] > T.PIT_DEPTH
                (start, width), = runs(col)
                assert abs(width * CELL - 0.30) <= CELL
                offsets.append((start + (width - 1) / 2) * CELL - yc)
        offsets = np.array(offsets)
        assert np.all((np.abs(offsets) >= 0.03 - CELL) & (np.abs(offsets) <= 0.15 + CELL))
        i = 0
        for n in stone_runs:
            signs = np.sign(offsets[i : i + n])
            assert np.all(signs[1:] == -signs[:-1])
            i += n


def test_stone_length_and_width_vary_apart(monkeypatch: pytest.MonkeyPatch) -> None:
    # A study of the stones' shape changes one constant; the other dimension keeps its size.
    monkeypatch.setattr(T, "STONE_WIDTH", 0.50)
    s = T.generate("steps", 5, 0)
    band = corridor_band(s)
    pieces = runs((s.heights[:, band] > T.PIT_DEPTH).any(axis=1))
    stones = [(a, n) for a, n in pieces if n * CELL < 0.5]  # not the platforms (1.0 m and up)
    assert len(stones) >= 2 * T.STONES_PER_RUN[0]  # two runs on a train tile
    assert all(n * CELL == pytest.approx(T.STONE_LENGTH) for _, n in stones)
    for a, n in stones:
        (_, width), = runs(s.heights[a + n // 2] > T.PIT_DEPTH)
        assert width * CELL == pytest.approx(0.50)


def test_stone_floor_raises_only_the_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    # The slots and the ground beside the stones take STONE_FLOOR; outside the corridor it
    # stays the pit, and the stones' tops stay at 0.
    monkeypatch.setattr(T, "STONE_FLOOR", -0.05)
    s = T.generate("steps", 1, 0)
    band = corridor_band(s)
    outside = np.ones(s.heights.shape[1], bool)
    outside[band] = False
    assert np.allclose(np.unique(s.heights[:, band]), [T.PIT_DEPTH, -0.05, 0.0])  # float32
    assert np.all(s.heights[:, outside] == T.PIT_DEPTH)
    # Two runs of 5-8 stones on a train tile; inside a run, the rows with no stone top are
    # the 4 cm slots (one before each stone, one after the last): floor across the corridor.
    slots = 0
    for a, n in runs(np.isclose(s.heights[:, band], -0.05).any(axis=1)):
        run = s.heights[a : a + n, band]
        no_top = ~(run == 0.0).any(axis=1)
        assert np.allclose(run[no_top], -0.05)
        slots += len(runs(no_top))
    assert slots >= 2 * (T.STONES_PER_RUN[0] + 1)


def bends(path: np.ndarray) -> list[float]:
    """Total heading change (deg) of each bend of a polyline, straights between them."""
    heading = np.unwrap(np.arctan2(*np.diff(path.astype(np.float64), axis=0).T[::-1]))
    dh = np.diff(heading)
    out = []
    for a, n in runs(np.abs(dh) > 1e-3):
        out.append(math.degrees(dh[a : a + n].sum()))
    return out


@pytest.mark.parametrize("layout,n_art", LAYOUTS)
@pytest.mark.parametrize("d", LEVELS)
def test_flat_curves_and_width(d: int, layout: str, n_art: int) -> None:
    width = spec("flat_width", d)
    for seed in SEEDS:
        s = sample("flat", d, seed, layout)
        b = bends(s.path)
        assert len(b) == n_art
        assert np.allclose(np.abs(b), spec("flat_deg", d), atol=2.0)
        # Heading is always 0 or +-angle: each bend either leaves +x or returns to it.
        assert np.all(np.abs(np.cumsum(b)) <= spec("flat_deg", d) + 2.0)
        # Width across the straight run-up, counted in the heights.
        # (Other parts of a sharply bent path may cross this column further out.)
        col = s.heights[round((s.spawn[0] + 0.6) / CELL)]
        iy = round(s.spawn[1] / CELL)
        ((_, n),) = [(a, n) for a, n in runs(col > T.PIT_DEPTH) if a <= iy < a + n]
        assert abs(n * CELL - width) <= CELL + 1e-9
        # The heights follow the path: its centreline is surface, and just beyond half the
        # width on either side (anywhere along it) is pit or another far-away part is not near.
        assert np.all(s.height_at(s.path[:, 0], s.path[:, 1]) == 0.0)
        tangent = np.gradient(s.path.astype(np.float64), axis=0)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
        normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
        for side in (-1, 1):
            out = s.path + side * (width / 2 + 2 * CELL) * normal
            # Skip the start cap; elsewhere the path never comes back within the pit margin.
            keep = np.arange(len(s.path)) > 2
            assert np.allclose(s.height_at(out[keep, 0], out[keep, 1]), T.PIT_DEPTH, atol=1e-6)
            inside = s.path + side * (width / 2 - 2 * CELL) * normal
            assert np.all(s.height_at(inside[:, 0], inside[:, 1]) == 0.0)


@pytest.mark.parametrize("kind", T.TERRAINS)
def test_spawn_on_surface_heading_along_path(kind: str) -> None:
    for layout, _ in LAYOUTS:
        for d in (1, 12):
            s = sample(kind, d, 0, layout)
            x, y, yaw = s.spawn
            assert (x, y) == pytest.approx(tuple(s.path[0]), abs=1e-5)
            assert abs(x - T.SPAWN_X) <= 0.05 + 1e-6
            assert abs(y - s.size[1] / 2) <= 0.05 + 1e-6
            heading = math.atan2(*(s.path[1] - s.path[0])[::-1])
            assert yaw == pytest.approx(heading, abs=1e-6)
            # Both feet have ground: everything from the rear heel (0.32 m back) to 0.25 m
            # ahead, 0.2 m to each side of the spawn (soles reach 0.13 m), is at 0.
            xx, yy = np.meshgrid(np.linspace(-0.35, 0.25, 13), np.linspace(-0.2, 0.2, 9))
            assert np.all(s.height_at(x + xx, y + yy) == 0.0)
            # Run-up of about 1.5 m: the first 1.3 m along the path is level ground.
            run_up = s.path[np.linalg.norm(s.path - s.path[0], axis=-1) <= 1.3]
            assert np.all(s.height_at(run_up[:, 0], run_up[:, 1]) == 0.0)
            # The success point is on the surface, with ~0.3 m of ground still beyond it.
            end, before = s.path[-1].astype(np.float64), s.path[-2].astype(np.float64)
            ahead = end + 0.25 * (end - before) / np.linalg.norm(end - before)
            assert s.height_at(*end) > T.PIT_DEPTH and s.height_at(*ahead) > T.PIT_DEPTH
            assert s.path_length == pytest.approx(
                np.linalg.norm(np.diff(s.path.astype(np.float64), axis=0), axis=-1).sum(), rel=1e-6
            )
            assert np.max(np.linalg.norm(np.diff(s.path, axis=0), axis=-1)) <= 0.1


@pytest.mark.parametrize("kind", T.TERRAINS)
def test_shape_dtype_and_fit(kind: str) -> None:
    for layout, _ in LAYOUTS:
        lx, wy = T.TILE_SIZE[layout]
        for d in (1, 11, 12):
            s = sample(kind, d, 1, layout)
            assert s.heights.dtype == np.float32
            assert s.heights.shape == (round(lx / CELL) + 1, round(wy / CELL) + 1)
            assert s.heights.shape == T.tile_shape(layout)
            assert s.origin == (0.0, 0.0) and s.cell == CELL
            assert s.path.dtype == np.float32 and s.path.shape[1] == 2
            h = s.heights
            assert np.all(h[0] == T.PIT_DEPTH) and np.all(h[-1] == T.PIT_DEPTH)
            assert np.all(h[:, 0] == T.PIT_DEPTH) and np.all(h[:, -1] == T.PIT_DEPTH)
            assert set(np.unique(h[h < 0])) <= {np.float32(T.PIT_DEPTH)}


@pytest.mark.parametrize("kind", T.TERRAINS)
def test_determinism(kind: str) -> None:
    a, b = T.generate(kind, 10, 5), T.generate(kind, 10, 5)
    assert np.array_equal(a.heights, b.heights) and np.array_equal(a.path, b.path)
    assert a.spawn == b.spawn and a.path_length == b.path_length
    c = T.generate(kind, 10, 6)
    assert not np.array_equal(a.heights, c.heights)
    assert a.path.shape != c.path.shape or not np.array_equal(a.path, c.path)


def resample(path: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points at arc lengths s along a polyline, and the unit left normals there."""
    p = path.astype(np.float64)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=-1))])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(p) - 2)
    d = p[k + 1] - p[k]
    seg = np.linalg.norm(d, axis=-1, keepdims=True)
    pts = p[k] + d * ((s - cum[k])[:, None] / seg)
    return pts, np.stack([-d[:, 1], d[:, 0]], -1) / seg


@pytest.mark.parametrize("kind,layout", [("flat", "eval"), ("flat", "train"), ("steps", "train")])
def test_path_progress_monotone_and_lateral_sign(kind: str, layout: str) -> None:
    s = sample(kind, 10, 0, layout)
    arc = np.linspace(0.0, s.path_length, 400)
    pts, left = resample(s.path, arc)
    prog, lat = T.path_progress(s.path, pts)
    assert np.all(np.diff(prog) > 0)
    assert np.allclose(prog, arc, atol=1e-3) and np.allclose(lat, 0.0, atol=1e-3)
    for off in (0.2, -0.2):
        prog_o, lat_o = T.path_progress(s.path, pts + off * left)
        assert np.all(np.sign(lat_o) == np.sign(off))
        assert np.median(np.abs(lat_o - off)) < 1e-3
        assert np.all(np.diff(prog_o) >= -1e-6)
    # Batched shape and the ends: before the start progress is 0, after the end the length.
    grid_pts = np.stack([pts[:10], pts[10:20]])
    p2, l2 = T.path_progress(s.path, grid_pts)
    assert p2.shape == (2, 10) and l2.shape == (2, 10)
    before = s.path[0] - np.array([0.5, 0.0])
    assert T.path_progress(s.path, before)[0] == pytest.approx(0.0, abs=1e-9)


def test_path_progress_simple_cases() -> None:
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    prog, lat = T.path_progress(path, np.array([[0.5, 0.2], [0.5, -0.3], [1.2, 0.5], [3.0, 3.0]]))
    assert prog == pytest.approx([0.5, 0.5, 1.5, 2.0])
    assert lat == pytest.approx([0.2, -0.3, -0.2, -2.0])  # beyond the end: offset from its line


@pytest.fixture(scope="module")
def grids() -> dict[str, T.TerrainGrid]:
    return {
        "steps": T.build_grid("steps", 2, 3, seed=7),
        "flat": T.build_grid("flat", 2, 2, seed=3, levels=[4, 12]),
    }


@pytest.mark.parametrize("kind", ["steps", "flat"])
def test_grid_matches_lone_samples(grids: dict[str, T.TerrainGrid], kind: str) -> None:
    g = grids[kind]
    nx, ny = g.tile_shape
    L, V = g.n_levels, g.n_variants
    assert g.heights.shape == (L * nx, V * ny) and g.heights.dtype == np.float32
    assert g.size == pytest.approx(((L * nx - 1) * CELL, (V * ny - 1) * CELL))
    assert g.levels.tolist() == ([1, 2] if kind == "steps" else [4, 12])
    p_max = g.path.shape[2]
    assert g.path.shape == (L, V, p_max, 2) and g.path_cum.shape == (L, V, p_max)
    assert g.spawn.shape == (L, V, 3) and g.tile_origin.shape == (L, V, 2)
    assert g.path_length.shape == (L, V) and g.path_n.shape == (L, V)
    for li, d in enumerate(g.levels):
        for v in range(V):
            seed = T.seed_for(int(d), v, 7 if kind == "steps" else 3)
            assert g.seeds[li, v] == seed
            s = T.generate(kind, int(d), seed)
            o = g.tile_origin[li, v]
            assert o.tolist() == pytest.approx([li * nx * CELL, v * ny * CELL])
            tile = g.heights[li * nx : (li + 1) * nx, v * ny : (v + 1) * ny]
            assert np.array_equal(tile, s.heights)
            n = g.path_n[li, v]
            assert n == len(s.path)
            assert np.allclose(g.path[li, v, :n], s.path + o, atol=1e-4)
            assert np.all(g.path[li, v, n:] == g.path[li, v, n - 1])  # padding repeats the end
            assert np.all(np.diff(g.path_cum[li, v]) >= 0) and g.path_cum[li, v, 0] == 0
            assert g.path_cum[li, v, -1] == pytest.approx(s.path_length, abs=1e-3)
            assert g.path_length[li, v] == pytest.approx(s.path_length, abs=1e-4)
            assert np.allclose(g.spawn[li, v], [s.spawn[0] + o[0], s.spawn[1] + o[1], s.spawn[2]])
            # World lookups agree with the tile, and the padded path gives the same progress.
            assert g.height_at(*g.spawn[li, v, :2]) == 0.0
            q = g.path[li, v, : n : 7] + np.array([0.05, 0.03], np.float32)
            p_pad, l_pad = T.path_progress(g.path[li, v], q)
            p_raw, l_raw = T.path_progress(g.path[li, v, :n], q)
            assert np.allclose(p_pad, p_raw) and np.allclose(l_pad, l_raw)


@pytest.mark.parametrize("kind", ["gaps", "hurdles", "steps"])
def test_walkway_bridges_gaps_and_leaves_out_bars(kind: str) -> None:
    # The walkway is the corridor at base level 0 from the back margin to the run-out, gaps,
    # bars and stone runs included; outside the corridor (and beyond its ends) it is pit.
    for seed in SEEDS:
        s = sample(kind, 10, seed)
        band = corridor_band(s)
        walk = s.walkway[:, band]
        along = np.flatnonzero((walk > T.PIT_DEPTH).all(axis=1))
        assert len(runs((walk > T.PIT_DEPTH).all(axis=1))) == 1  # one unbroken stretch
        assert np.all(walk[along] == 0.0)
        outside = np.ones(s.walkway.shape[1], bool)
        outside[band] = False
        assert np.all(s.walkway[:, outside] == T.PIT_DEPTH)
        # It covers every surface sample of the heightfield, and the features differ from it.
        surface = s.heights > T.PIT_DEPTH
        assert np.all(s.walkway[surface] > T.PIT_DEPTH)
        assert np.any(s.heights != s.walkway)
        assert s.walkway.dtype == np.float32 and s.walkway.shape == s.heights.shape
        # The path's end (the success point) lies on it.
        end = s.path[-1]
        assert s.walkway_at(np.array([end[0]]), np.array([end[1]]))[0] == 0.0


@pytest.mark.parametrize("kind", ["flat", "stairs"])
def test_walkway_is_the_heights_where_nothing_is_bridged(kind: str) -> None:
    s = sample(kind, 10, 0)
    assert s.walkway is s.heights  # one array, not a copy
    g = T.build_grid(kind, 2, 2, seed=1)
    assert g.walkway is g.heights


def test_grid_walkway_matches_lone_samples() -> None:
    g = T.build_grid("gaps", 2, 2, seed=5)
    nx, ny = g.tile_shape
    assert g.walkway is not g.heights and g.walkway.shape == g.heights.shape
    for li, d in enumerate(g.levels):
        for v in range(g.n_variants):
            s = T.generate("gaps", int(d), int(g.seeds[li, v]))
            tile = g.walkway[li * nx : (li + 1) * nx, v * ny : (v + 1) * ny]
            assert np.array_equal(tile, s.walkway)


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError, match="flat, gaps, hurdles, stairs, steps"):
        T.generate("mud", 1, 0)
    for d in (0, 13, 2.5, True, "3"):
        with pytest.raises(ValueError, match=r"1\.\.12"):
            T.generate("gaps", d, 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"1\.\.12"):
        T.artifact_size("steps", 13)
    with pytest.raises(ValueError, match=r"1\.\.12"):
        T.flat_curve_deg(0)
    with pytest.raises(ValueError, match="gaps"):
        T.artifact_size("lava", 1)
    with pytest.raises(ValueError, match='"train".*"eval"'):
        T.generate("stairs", 1, 0, layout="test")
    with pytest.raises(ValueError, match=r"1\.\.12"):
        T.build_grid("gaps", 1, 1, seed=0, levels=[13])
    with pytest.raises(ValueError, match="flat"):
        T.build_grid("sand", 1, 1, seed=0)
    assert T.generate(T.TerrainKind.GAPS, np.int64(3), 0).kind == "gaps"
