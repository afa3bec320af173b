"""Procedural terrain tiles for the five terrain kinds, and the level x variant grid they fill.

Pure numpy (no jax, no mujoco): the simulator writes `TerrainGrid.heights` into a MuJoCo
hfield and looks the per-tile tables up by (level, variant) inside jitted code.

Geometry (all lengths in metres, tile-local coordinates unless said "world")
---------------------------------------------------------------------------
* A sample is a tile of fixed size `TILE_SIZE[layout]` = (length_x, width_y), the same for
  every kind and difficulty 1..12 (it is the envelope of the largest kind in each direction:
  stepping stones at d12 set the length, the flat curved path at d12 the width).
* `heights[ix, iy]` is the surface height at x = ix * CELL, y = iy * CELL (sample points are
  cell centres, so a feature covering n samples is n * CELL long: a 4 cm gap is 2 samples).
  MuJoCo's surface is linear between samples, so that length holds at half a wall's height:
  at the top a gap of n samples opens n + 1 cells and a raised piece is flat over n - 1
  (a 0.30 m stone's top is 0.28 m, the d1 stones' 4 cm gaps open 6 cm).
  MuJoCo's `hfield_data` is row-major with rows along y: write `heights.T`, normalised.
* `walkway[ix, iy]` is the level of the walkway there, what the base's height is measured
  from (observation, base reward, guide target, the low-base fall): `heights` with each gap
  bridged (a gap's floor is not what the robot walks on) and each hurdle bar left out (nor
  is a bar's top: the gantry keeps the base at its height above the floor, and a robot
  stepping over a bar has not sunk). Equal to `heights` on flat and stairs; pit outside the
  walkway, so walking off it stays a fall.
* The walking surface base level is 0.0. Where there is nothing to stand on the height is
  `PIT_DEPTH` (-1 m): stepping there is a fall. Every kind is a walkway with pit outside it:
  - gaps, hurdles, stairs: a straight corridor `CORRIDOR_WIDTH` (1.5 m) wide along +x;
  - steps: the same corridor for the run-up, the platforms between stone runs and the
    run-out, with only the stones (0.30 m x 0.30 m, top at 0) in between;
  - flat: a curved path of the difficulty's width (surface = points within width/2 of the
    centreline), pit outside.
* The path starts at `spawn` = (x ~ 0.5, y ~ width_y / 2, yaw 0) with a few cm of random
  offset in x and y, heads +x, runs ~1.5 m to the first artifact and ends `END_MARGIN`
  (0.3 m) before the end of the 1.5 m run-out; its end is the success point. The surface
  also reaches `BACK_MARGIN` behind the spawn so the heels have ground.
* Tile borders are always pit, so tiles can be laid edge to edge in a grid.

Artifacts (train layout: 2 consecutive, eval layout: 7), 1.0-1.4 m apart unless said
-------------------------------------------------------------------------------------
* gaps: one hole across the corridor, `artifact_size` long along the path.
* hurdles: one bar `HURDLE_THICKNESS` (8 cm) thick along x across the corridor,
  `artifact_size` high.
* stairs: one flight of a random 5..8 risers of `artifact_size` with 0.30 m treads.
  Flights alternate up, down, up, ... (landings between them), so heights stay bounded; a
  down flight never goes below base level 0 and leaves at most 3 risers of height, so the
  surface never climbs more than 11 risers.
* steps: one run of a random 5..8 stepping stones; consecutive stones (and the platforms
  either side of the run) are `artifact_size` apart along the path; stones alternate
  left/right of the centreline by a random 3..15 cm (the first side random per run); the
  path itself runs straight down the corridor's middle.
* flat: one arc of radius `FLAT_TURN_RADIUS` bending by `flat_curve_deg(d)`. A bend taken
  while heading along +x goes left or right at random (towards the tile centre once the path
  has drifted more than `FLAT_CENTRE_BAND` sideways); a bend taken while heading off +x turns
  back to +x. So the path heading is always 0 or +-angle (every other bend is a free
  choice) and the path makes headway along +x. Bends are joined by 0.8-1.2 m straights,
  those heading +x lengthened where needed so that no two distant parts of the path come
  closer than width + `FLAT_CLEARANCE` (no shortcuts across the pit).

Difficulty: integers 1..12; d1..d10 are evenly spaced between the SPEC end values and d11,
d12 continue the same spacing (d12 ~ 20 % beyond d10, as SPEC uses for evaluation).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence

import numpy as np

from mjx_biped.config import TerrainConfig


class TerrainKind(enum.StrEnum):
    """The five terrain types; the value is the name used in configs and on the CLI."""

    FLAT = "flat"
    GAPS = "gaps"
    HURDLES = "hurdles"
    STAIRS = "stairs"
    STEPS = "steps"


TERRAINS: tuple[str, ...] = tuple(k.value for k in TerrainKind)
LAYOUTS: tuple[str, ...] = ("train", "eval")
N_ARTIFACTS: dict[str, int] = {"train": 2, "eval": 7}
MIN_DIFFICULTY, MAX_DIFFICULTY = 1, 12
SPEC_LEVELS = 10  # d1..d10 span the SPEC end values

CELL = 0.02  # m, sample spacing of the heightfield
PIT_DEPTH = -1.0  # m, height where there is nothing to stand on
# No walking surface lies below base level 0 (down flights stop there), so a sole this far
# under it is in a pit: off the flat path, in a gap, between stepping stones.
IN_PIT_BELOW = -0.1  # m
# Envelope of every kind at d1..d12: eight stones at d12 per run need up to 18.5 m (train) and
# 59.1 m (eval) of length; the flat path's surface reaches up to 3.9 m (train) / 4.1 m (eval)
# sideways of the start. Train: 951 x 421 samples (1.6 MB float32), so a 10 x 16 grid is 256 MB.
TILE_SIZE: dict[str, tuple[float, float]] = {"train": (19.0, 8.4), "eval": (60.0, 9.0)}

# Layout of a walkway, metres.
SPAWN_X = 0.6
SPAWN_JITTER = 0.05  # +- random offset of the spawn (and the whole walkway) in x and y
RUN_UP = (1.4, 1.6)  # spawn -> first artifact
SPACING = (1.0, 1.4)  # end of one artifact -> start of the next
RUN_OUT = 1.5  # last artifact -> end of the surface
END_MARGIN = 0.3  # success point lies this far before the end of the surface
BACK_MARGIN = 0.4  # surface behind the spawn: the rear heel stands 0.32 m back
PATH_STEP = 0.05  # max spacing of the centreline polyline
EDGE_MARGIN = 0.1  # surface keeps at least this far from the tile border
CORRIDOR_WIDTH = 1.5

HURDLE_THICKNESS = 0.08
TREAD = 0.30
STAIRS_PER_FLIGHT = (5, 8)
MAX_STAIR_LEVEL_LEFT = 3  # risers a down flight may leave above base level
STONES_PER_RUN = (5, 8)
# Along the path. TILE_SIZE is sized for it: of the d12 tiles of seeds 0-59 (train and
# eval), all fit up to 0.32 m, and at 0.34 m 3 of 120 overrun, which generate() refuses.
STONE_LENGTH = 0.30
STONE_WIDTH = 0.30  # across it
STONE_OFFSET = (0.03, 0.15)  # magnitude of the alternating lateral offset
# Height of the ground between and beside a run's stones: the pit. A study of what the
# slots cost a four-sphere sole raises it (a sole in a shallow slot is caught, not lost).
STONE_FLOOR = PIT_DEPTH

FLAT_TURN_RADIUS = 0.75  # tight enough that a 142 deg bend fits the tile, wide enough to walk
FLAT_STRAIGHT = (0.8, 1.2)  # straight after each bend (before lengthening for clearance)
FLAT_CENTRE_BAND = 0.5  # lateral drift beyond which a free bend turns back towards the centre
FLAT_CLEARANCE = 0.3  # pit kept between distant parts of the path
_FLAT_NEAR_ARC = 2.5  # path points closer than this along the path may be close in space

# (d1 value, d10 value) per kind; flat has two parameters.
_RANGES: dict[str, tuple[float, float]] = {
    "flat": (20.0, 120.0),  # curve angle, degrees
    "flat_width": (1.1, 0.9),  # path width
    "gaps": (0.10, 1.00),  # gap length along the path
    "hurdles": (0.13, 0.38),  # hurdle height
    "stairs": (0.017, 0.17),  # riser height
    "steps": (0.04, 0.40),  # gap between consecutive stones along the path
}


# --------------------------------------------------------------------------- validation


def _check_kind(kind: str | TerrainKind) -> TerrainKind:
    try:
        return TerrainKind(kind)
    except ValueError:
        valid = ", ".join(TERRAINS)
        raise ValueError(f"unknown terrain kind {kind!r}; valid kinds: {valid}") from None


def _check_difficulty(difficulty: int) -> int:
    ok = isinstance(difficulty, (int, np.integer)) and not isinstance(difficulty, (bool, np.bool_))
    if not ok or not MIN_DIFFICULTY <= int(difficulty) <= MAX_DIFFICULTY:
        valid = f"{MIN_DIFFICULTY}..{MAX_DIFFICULTY}"
        raise ValueError(f"difficulty must be an integer in {valid}, got {difficulty!r}")
    return int(difficulty)


def _check_layout(layout: str) -> str:
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}; valid layouts: \"train\", \"eval\"")
    return layout


def _check_seed(seed: int) -> int:
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or int(seed) < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def check_config(cfg: TerrainConfig) -> None:
    """Raise ValueError, naming the keys and what is valid, for a TerrainConfig that
    build_grid would refuse; cheap, so a config is judged before any tile is generated."""
    problems = []
    if cfg.kind not in TERRAINS:  # worded as make_env words it
        problems.append(f"unknown terrain {cfg.kind!r}; valid: {', '.join(TERRAINS)}")
    if cfg.layout not in LAYOUTS:
        problems.append(f"terrain.layout must be one of {', '.join(LAYOUTS)}, got {cfg.layout!r}")
    if not isinstance(cfg.seed, int) or cfg.seed < 0:
        problems.append(f"terrain.seed must be an integer >= 0, got {cfg.seed!r}")
    for key in ("n_levels", "n_variants"):
        if getattr(cfg, key) < 1:
            problems.append(f"terrain.{key} must be >= 1, got {getattr(cfg, key)}")
    if cfg.levels:
        if any(not MIN_DIFFICULTY <= d <= MAX_DIFFICULTY for d in cfg.levels):
            problems.append(f"terrain.levels must be difficulties in {MIN_DIFFICULTY}.."
                            f"{MAX_DIFFICULTY}, got {list(cfg.levels)}")
        if len(cfg.levels) != cfg.n_levels:
            problems.append(f"terrain.levels ({list(cfg.levels)}) must name terrain.n_levels "
                            f"({cfg.n_levels}) difficulties")
    elif cfg.n_levels > MAX_DIFFICULTY:  # rows 1..n_levels are the difficulties
        problems.append(f"terrain.n_levels must be in 1..{MAX_DIFFICULTY} without terrain.levels,"
                        f" got {cfg.n_levels}")
    if problems:
        raise ValueError("; ".join(problems))


# --------------------------------------------------------------------------- difficulty


def _lerp(name: str, difficulty: int) -> float:
    lo, hi = _RANGES[name]
    return lo + (hi - lo) * (_check_difficulty(difficulty) - 1) / (SPEC_LEVELS - 1)


def flat_curve_deg(difficulty: int) -> float:
    """Bend angle of each curve of the flat path at this difficulty, degrees."""
    return _lerp("flat", difficulty)


def flat_path_width(difficulty: int) -> float:
    """Width of the flat curved path at this difficulty, metres."""
    return _lerp("flat_width", difficulty)


def artifact_size(kind: str | TerrainKind, difficulty: int) -> float:
    """The SPEC parameter of one artifact (m; for flat the curve angle in degrees)."""
    return _lerp(_check_kind(kind).value, difficulty)


# --------------------------------------------------------------------------- samples


@dataclasses.dataclass(frozen=True, eq=False)
class TerrainSample:
    """One generated tile: heights, the path centreline and the spawn pose."""

    kind: str
    difficulty: int
    layout: str
    seed: int
    heights: np.ndarray  # (nx, ny) float32, m; heights[ix, iy] at origin + (ix, iy) * cell
    walkway: np.ndarray  # (nx, ny) float32, m: heights with gaps bridged, bars left out
    cell: float  # m
    origin: tuple[float, float]  # world xy of heights[0, 0]; (0, 0) for a lone sample
    path: np.ndarray  # (P, 2) float32 centreline, tile coords, <= PATH_STEP apart; path[0] = spawn
    path_length: float  # m, arc length from the spawn to the success point (path[-1])
    spawn: tuple[float, float, float]  # x, y, yaw (rad), tile coords

    @property
    def size(self) -> tuple[float, float]:
        """Extent (x, y) of the tile in metres."""
        nx, ny = self.heights.shape
        return ((nx - 1) * self.cell, (ny - 1) * self.cell)

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear surface height at world points (x, y); PIT_DEPTH outside the tile."""
        return _bilinear(self.heights, self.cell, self.origin, x, y)

    def walkway_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear walkway level at world points (x, y); PIT_DEPTH outside the tile."""
        return _bilinear(self.walkway, self.cell, self.origin, x, y)


def _bilinear(
    heights: np.ndarray, cell: float, origin: tuple[float, float], x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
    nx, ny = heights.shape
    fx = (x - origin[0]) / cell
    fy = (y - origin[1]) / cell
    inside = (fx >= 0) & (fx <= nx - 1) & (fy >= 0) & (fy <= ny - 1)
    ix = np.clip(np.floor(fx), 0, nx - 2).astype(np.int64)
    iy = np.clip(np.floor(fy), 0, ny - 2).astype(np.int64)
    tx = np.clip(fx - ix, 0.0, 1.0)
    ty = np.clip(fy - iy, 0.0, 1.0)
    h = heights.astype(np.float64)
    z = (
        h[ix, iy] * (1 - tx) * (1 - ty)
        + h[ix + 1, iy] * tx * (1 - ty)
        + h[ix, iy + 1] * (1 - tx) * ty
        + h[ix + 1, iy + 1] * tx * ty
    )
    return np.where(inside, z, PIT_DEPTH)


def tile_shape(layout: str) -> tuple[int, int]:
    """Number of samples (nx, ny) of one tile of this layout."""
    lx, wy = TILE_SIZE[_check_layout(layout)]
    return (round(lx / CELL) + 1, round(wy / CELL) + 1)


def _idx(x: float) -> int:
    return int(round(x / CELL))


class _Polyline:
    """A turtle that lays a dense centreline out of straights and circular arcs."""

    def __init__(self, x: float, y: float) -> None:
        self.pts: list[np.ndarray] = [np.array([[x, y]])]
        self.heading = 0.0

    @property
    def end(self) -> np.ndarray:
        """The last point laid."""
        return self.pts[-1][-1]

    def straight(self, length: float) -> None:
        """Go straight on for `length` metres."""
        n = max(1, math.ceil(length / PATH_STEP - 1e-9))
        s = np.arange(1, n + 1) * (length / n)
        d = np.array([math.cos(self.heading), math.sin(self.heading)])
        self.pts.append(self.end + s[:, None] * d)

    def arc(self, angle: float, radius: float) -> None:
        """Turn by `angle` rad (left positive) along a circle of `radius`."""
        n = max(1, math.ceil(abs(angle) * radius / PATH_STEP - 1e-9))
        sign = 1.0 if angle > 0 else -1.0
        h0 = self.heading
        # The centre sits on the inside of the bend; points keep distance `radius` from it.
        left = lambda h: np.stack([-np.sin(h), np.cos(h)], axis=-1)  # noqa: E731
        centre = self.end + sign * radius * left(h0)
        h = h0 + np.arange(1, n + 1) * (angle / n)
        self.pts.append(centre - sign * radius * left(h))
        self.heading = h0 + angle

    def points(self) -> np.ndarray:
        """All points laid so far, (N, 2)."""
        return np.concatenate(self.pts, axis=0)


def _cumlen(path: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path.astype(np.float64), axis=0), axis=-1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _straight_path(x0: float, x1: float, y: float) -> np.ndarray:
    n = max(1, math.ceil((x1 - x0) / PATH_STEP - 1e-9))
    xs = np.linspace(x0, x1, n + 1)
    return np.stack([xs, np.full_like(xs, y)], axis=-1)


def _walkway(
    kind: TerrainKind, difficulty: int, rng: np.random.Generator, n_art: int, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float]]:
    """Straight corridor kinds (gaps, hurdles, stairs, steps): heights, walkway, path, spawn."""
    nx, ny = shape
    yc = (ny - 1) * CELL / 2 + rng.uniform(-SPAWN_JITTER, SPAWN_JITTER)
    xs = SPAWN_X + rng.uniform(-SPAWN_JITTER, SPAWN_JITTER)
    size = artifact_size(kind, difficulty)

    # Heights along the corridor; features overwrite it in order (stairs rewrite everything
    # after a riser, which is how a level change carries forward).
    profile = np.full(nx, PIT_DEPTH)
    i_start = _idx(xs - BACK_MARGIN)
    profile[i_start:] = 0.0
    stones: list[tuple[int, int, float]] = []  # (first ix, n samples, lateral centre y)
    level = 0  # stairs: risers above base level
    c = _idx(xs + rng.uniform(*RUN_UP))
    for k in range(n_art):
        if k > 0:
            c += _idx(rng.uniform(*SPACING))
        if kind is TerrainKind.GAPS:
            n = _idx(size)
            profile[c : c + n] = PIT_DEPTH
        elif kind is TerrainKind.HURDLES:
            n = _idx(HURDLE_THICKNESS)
            profile[c : c + n] = size
        elif kind is TerrainKind.STAIRS:
            if k % 2 == 0:
                count, step = int(rng.integers(STAIRS_PER_FLIGHT[0], STAIRS_PER_FLIGHT[1] + 1)), 1
            else:
                # Leave 0..MAX_STAIR_LEVEL_LEFT risers so the next up flight stays bounded.
                lo = max(STAIRS_PER_FLIGHT[0], level - MAX_STAIR_LEVEL_LEFT)
                count, step = int(rng.integers(lo, min(STAIRS_PER_FLIGHT[1], level) + 1)), -1
            tread = _idx(TREAD)
            for j in range(count):
                level += step
                profile[c + j * tread :] = level * size
            n = count * tread
        else:  # STEPS
            count = int(rng.integers(STONES_PER_RUN[0], STONES_PER_RUN[1] + 1))
            gap, stone = _idx(size), _idx(STONE_LENGTH)
            side = rng.choice([-1.0, 1.0])
            mags = rng.uniform(*STONE_OFFSET, size=count)
            n = count * stone + (count + 1) * gap
            profile[c : c + n] = STONE_FLOOR
            for j in range(count):
                offset = side * (-1.0) ** j * mags[j]
                stones.append((c + gap + j * (stone + gap), stone, yc + offset))
        c += n
    i_end = c + _idx(RUN_OUT)
    profile[i_end:] = PIT_DEPTH

    iy = np.arange(ny)
    iy0 = _idx(yc - CORRIDOR_WIDTH / 2)
    corridor = (iy >= iy0) & (iy < iy0 + _idx(CORRIDOR_WIDTH))
    heights = np.where(corridor[None, :], profile[:, None], PIT_DEPTH)
    for i0, n, y in stones:
        j0 = _idx(y - STONE_WIDTH / 2)
        heights[i0 : i0 + n, j0 : j0 + _idx(STONE_WIDTH)] = 0.0
    # The walkway: the stairs' own surface; for gaps, bars and stone runs, which all sit at
    # base level 0, the whole corridor at 0 from behind the spawn to the end of the run-out.
    if kind is TerrainKind.STAIRS:
        walkway = heights
    else:
        along = np.zeros(nx, bool)
        along[i_start:i_end] = True
        walkway = np.where(along[:, None] & corridor[None, :], 0.0, PIT_DEPTH)

    path = _straight_path(xs, i_end * CELL - END_MARGIN, yc)
    return heights, walkway, path, (xs, yc, 0.0)


def _flat(
    difficulty: int, rng: np.random.Generator, n_art: int, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
    """The curved flat path: heights (surface within width/2 of the centreline), path, spawn."""
    nx, ny = shape
    angle = math.radians(flat_curve_deg(difficulty))
    width = flat_path_width(difficulty)
    yc = (ny - 1) * CELL / 2 + rng.uniform(-SPAWN_JITTER, SPAWN_JITTER)
    xs = SPAWN_X + rng.uniform(-SPAWN_JITTER, SPAWN_JITTER)
    run_up = rng.uniform(*RUN_UP)
    straights = rng.uniform(*FLAT_STRAIGHT, size=n_art)
    coins = rng.random(n_art) < 0.5  # drawn up front so retries below reuse the same draws

    extra = 0.0  # added to the straights that head along +x, until the path clears itself
    for _ in range(200):
        line = _Polyline(xs, yc)
        line.straight(run_up)
        turn = 0  # current heading in units of `angle`: 0 or +-1
        for k in range(n_art):
            if turn == 0:
                drift = line.end[1] - yc
                if abs(drift) > FLAT_CENTRE_BAND:
                    sign = -1 if drift > 0 else 1
                else:
                    sign = 1 if coins[k] else -1
            else:
                sign = -turn
            line.arc(sign * angle, FLAT_TURN_RADIUS)
            turn += sign
            if k < n_art - 1:
                line.straight(straights[k] + (extra if turn == 0 else 0.0))
        line.straight(RUN_OUT - END_MARGIN)
        n_path = sum(len(p) for p in line.pts)
        line.straight(END_MARGIN)
        centre = line.points()
        if _clears_itself(centre, width + FLAT_CLEARANCE):
            break
        extra += 0.1
    else:  # pragma: no cover - the straights grow until the bends are far apart
        raise RuntimeError("flat path could not be laid without overlapping itself")

    dist = _distance_map(centre, shape, reach=width / 2 + CELL)
    # Square the round cap behind the spawn off at BACK_MARGIN, like the straight walkways
    # (the path never comes back that far: every bend pair still advances along +x).
    behind = np.arange(nx)[:, None] < _idx(xs - BACK_MARGIN)
    heights = np.where((dist <= width / 2) & ~behind, 0.0, PIT_DEPTH)
    return heights, centre[:n_path], (xs, yc, 0.0)


def _clears_itself(centre: np.ndarray, min_dist: float) -> bool:
    """True when points far apart along the path are at least `min_dist` apart in space."""
    cum = _cumlen(centre)
    far = np.abs(cum[:, None] - cum[None, :]) >= _FLAT_NEAR_ARC
    d = np.linalg.norm(centre[:, None, :] - centre[None, :, :], axis=-1)
    return bool(np.all(d[far] >= min_dist))


def _distance_map(line: np.ndarray, shape: tuple[int, int], reach: float) -> np.ndarray:
    """Distance of every sample to the polyline (inf beyond `reach`); windowed per segment."""
    nx, ny = shape
    dist = np.full(shape, np.inf)
    r = math.ceil(reach / CELL) + 1
    for a, b in zip(line[:-1], line[1:]):
        i0 = max(0, math.floor(min(a[0], b[0]) / CELL) - r)
        i1 = min(nx, math.ceil(max(a[0], b[0]) / CELL) + r + 1)
        j0 = max(0, math.floor(min(a[1], b[1]) / CELL) - r)
        j1 = min(ny, math.ceil(max(a[1], b[1]) / CELL) + r + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        px = np.arange(i0, i1)[:, None] * CELL - a[0]
        py = np.arange(j0, j1)[None, :] * CELL - a[1]
        d = b - a
        t = np.clip((px * d[0] + py * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
        seg = np.hypot(px - t * d[0], py - t * d[1])
        np.minimum(dist[i0:i1, j0:j1], seg, out=dist[i0:i1, j0:j1])
    return dist


_LAYOUT_INDEX = {name: i for i, name in enumerate(LAYOUTS)}
_KIND_INDEX = {name: i for i, name in enumerate(TERRAINS)}


def generate(
    kind: str | TerrainKind, difficulty: int, seed: int, layout: str = "train"
) -> TerrainSample:
    """Generate one terrain tile; identical inputs give identical arrays."""
    k = _check_kind(kind)
    d = _check_difficulty(difficulty)
    layout = _check_layout(layout)
    seed = _check_seed(seed)
    # Mix every input into the stream so tiles of different levels/kinds are independent.
    rng = np.random.default_rng([seed, _KIND_INDEX[k.value], d, _LAYOUT_INDEX[layout]])
    shape = tile_shape(layout)
    n_art = N_ARTIFACTS[layout]
    if k is TerrainKind.FLAT:
        heights, path, spawn = _flat(d, rng, n_art, shape)
        walkway = heights  # the path is all surface: nothing to bridge
    else:
        heights, walkway, path, spawn = _walkway(k, d, rng, n_art, shape)

    # Internal invariant, not user error: the tile size must hold every kind at d1..d12.
    m = _idx(EDGE_MARGIN)
    surface = heights > PIT_DEPTH
    if surface[:m].any() or surface[-m:].any() or surface[:, :m].any() or surface[:, -m:].any():
        raise RuntimeError(f"{k.value} d{d} seed {seed} does not fit TILE_SIZE[{layout!r}]")

    path = path.astype(np.float32)
    same = walkway is heights  # flat, stairs: one array, so a grid of them stores one
    heights = heights.astype(np.float32)
    return TerrainSample(
        kind=k.value,
        difficulty=d,
        layout=layout,
        seed=seed,
        heights=heights,
        walkway=heights if same else walkway.astype(np.float32),
        cell=CELL,
        origin=(0.0, 0.0),
        path=path,
        path_length=float(_cumlen(path)[-1]),
        spawn=(float(spawn[0]), float(spawn[1]), float(spawn[2])),
    )


# --------------------------------------------------------------------------- path geometry


def path_progress(path: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Progress (arc length of the nearest path point) and signed lateral offset (left +) of xy.

    `path` is (P, 2), `xy` is (..., 2); both outputs are (...). Zero-length segments (a padded grid path) are allowed: ties go to the earlier segment, so
    padding never changes the answer. Beyond the ends, progress clamps to 0 / the path length.
    """
    path = np.asarray(path, np.float64)
    p = np.asarray(xy, np.float64)[..., None, :]  # (..., 1, 2)
    a, d = path[:-1], np.diff(path, axis=0)  # (S, 2)
    seg_len = np.linalg.norm(d, axis=-1)
    rel = p - a  # (..., S, 2)
    t = np.clip(np.sum(rel * d, axis=-1) / np.maximum(seg_len**2, 1e-12), 0.0, 1.0)
    err = rel - t[..., None] * d
    k = np.argmin(np.sum(err**2, axis=-1), axis=-1)[..., None]  # first minimum wins ties
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    t_k = np.take_along_axis(t, k, axis=-1)[..., 0]
    k = k[..., 0]
    progress = cum[k] + t_k * seg_len[k]
    d_k, rel_k = d[k], np.take_along_axis(rel, k[..., None, None], axis=-2)[..., 0, :]
    cross = d_k[..., 0] * rel_k[..., 1] - d_k[..., 1] * rel_k[..., 0]
    lateral = cross / np.maximum(seg_len[k], 1e-12)
    return progress, lateral


# --------------------------------------------------------------------------- grid


def seed_for(level: int, variant: int, seed: int) -> int:
    """The seed of the tile (level, variant) of a grid built with `seed`."""
    entropy = [_check_seed(seed), int(level), int(variant)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


@dataclasses.dataclass(frozen=True, eq=False)
class TerrainGrid:
    """Tiles of one kind laid edge to edge: levels along world x, variants along world y.

    Tile (l, v) (difficulty `levels[l]`, variant v) is `heights[l*nx:(l+1)*nx, v*ny:(v+1)*ny]`
    with (nx, ny) = `tile_shape`, and its heights[0, 0] sits at world `tile_origin[l, v]`
    = (l * nx * cell, v * ny * cell); heights[0, 0] of the grid sits at world (0, 0). Tile
    borders are pit, so no extra border is needed. All tables are in world coordinates.
    In MuJoCo: hfield nrow = NY, ncol = NX, data = normalised `heights.T`, half-size
    (size[0] / 2, size[1] / 2), geom placed at (size[0] / 2, size[1] / 2, min height).

    Path tables are padded to P_max points per tile by repeating the last point (zero-length
    segments, so nearest-segment progress is unchanged when ties go to the earlier segment;
    `path_n` gives the real count) and `path_cum` repeats the path length.
    """

    kind: str
    layout: str
    cell: float  # m
    heights: np.ndarray  # (NX, NY) float32, m; world x = ix * cell, y = iy * cell
    # (NX, NY) float32 m, the tiles' walkway levels; the very `heights` array where every
    # tile's walkway is its heights (flat, stairs), so those grids take no extra memory.
    walkway: np.ndarray
    tile_shape: tuple[int, int]  # (nx, ny) samples per tile
    levels: np.ndarray  # (L,) int32 difficulty of each row of tiles
    seeds: np.ndarray  # (L, V) int64 seed given to generate() for each tile
    tile_origin: np.ndarray  # (L, V, 2) float32 world xy of each tile's heights[0, 0]
    path: np.ndarray  # (L, V, P_max, 2) float32 world centreline, padded with its last point
    path_cum: np.ndarray  # (L, V, P_max) float32 arc length at each path point, padded
    path_n: np.ndarray  # (L, V) int32 number of real path points
    path_length: np.ndarray  # (L, V) float32 m, spawn to success point
    spawn: np.ndarray  # (L, V, 3) float32 world x, y, yaw (rad)

    @property
    def size(self) -> tuple[float, float]:
        """World extent (x, y) in metres covered by `heights` (from world (0, 0))."""
        nx, ny = self.heights.shape
        return ((nx - 1) * self.cell, (ny - 1) * self.cell)

    @property
    def n_levels(self) -> int:
        """Number of difficulty rows L."""
        return len(self.levels)

    @property
    def n_variants(self) -> int:
        """Number of random variants V per level."""
        return self.seeds.shape[1]

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear surface height at world points (x, y); PIT_DEPTH outside the grid."""
        return _bilinear(self.heights, self.cell, (0.0, 0.0), x, y)

    def walkway_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Bilinear walkway level at world points (x, y); PIT_DEPTH outside the grid."""
        return _bilinear(self.walkway, self.cell, (0.0, 0.0), x, y)


def build_grid(
    kind: str | TerrainKind,
    n_levels: int,
    n_variants: int,
    seed: int,
    layout: str = "train",
    levels: Sequence[int] | None = None,
) -> TerrainGrid:
    """Generate n_levels x n_variants tiles (levels default 1..n_levels) into one heightfield."""
    k = _check_kind(kind)
    layout = _check_layout(layout)
    seed = _check_seed(seed)
    if levels is None:
        levels = range(1, n_levels + 1)
    levels = [_check_difficulty(d) for d in levels]
    if len(levels) != n_levels or n_levels < 1 or n_variants < 1:
        raise ValueError(
            f"need n_levels >= 1 levels (got {n_levels}, levels {levels}) and n_variants >= 1"
        )
    nx, ny = tile_shape(layout)
    heights = np.empty((n_levels * nx, n_variants * ny), np.float32)
    walkway: np.ndarray | None = None  # allocated at the first tile whose walkway differs
    seeds = np.zeros((n_levels, n_variants), np.int64)
    origin = np.zeros((n_levels, n_variants, 2), np.float64)
    spawn = np.zeros((n_levels, n_variants, 3), np.float64)
    length = np.zeros((n_levels, n_variants), np.float64)
    paths: list[list[np.ndarray]] = []
    for li, d in enumerate(levels):
        paths.append([])
        for v in range(n_variants):
            seeds[li, v] = seed_for(d, v, seed)
            s = generate(k, d, int(seeds[li, v]), layout)
            tile = (slice(li * nx, (li + 1) * nx), slice(v * ny, (v + 1) * ny))
            heights[tile] = s.heights
            if walkway is None and s.walkway is not s.heights:
                walkway = heights.copy()  # the tiles so far have walkway == heights
            if walkway is not None:
                walkway[tile] = s.walkway
            origin[li, v] = (li * nx * CELL, v * ny * CELL)
            spawn[li, v] = (*(np.asarray(s.spawn[:2]) + origin[li, v]), s.spawn[2])
            length[li, v] = s.path_length
            paths[li].append(s.path.astype(np.float64) + origin[li, v])

    p_max = max(len(p) for row in paths for p in row)
    path = np.zeros((n_levels, n_variants, p_max, 2), np.float64)
    cum = np.zeros((n_levels, n_variants, p_max), np.float64)
    path_n = np.zeros((n_levels, n_variants), np.int32)
    for li in range(n_levels):
        for v in range(n_variants):
            p = paths[li][v]
            n = len(p)
            path[li, v, :n], path[li, v, n:] = p, p[-1]
            c = _cumlen(p)
            cum[li, v, :n], cum[li, v, n:] = c, c[-1]
            path_n[li, v] = n
    return TerrainGrid(
        kind=k.value,
        layout=layout,
        cell=CELL,
        heights=heights,
        walkway=heights if walkway is None else walkway,
        tile_shape=(nx, ny),
        levels=np.asarray(levels, np.int32),
        seeds=seeds,
        tile_origin=origin.astype(np.float32),
        path=path.astype(np.float32),
        path_cum=cum.astype(np.float32),
        path_n=path_n,
        path_length=length.astype(np.float32),
        spawn=spawn.astype(np.float32),
    )
