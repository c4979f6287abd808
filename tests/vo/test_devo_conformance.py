"""Conformance with the official DEVO tracker, step by step, on its recorded trace.

``../shared/reference/devo_tracker_trace.npz`` (described in ``devo_tracker_trace.md`` beside it)
holds the inputs of three runs of the official tracker (tum-vision/DEVO, on CPU, seeded weights
in the official checkpoint layout) and its outputs after every grid and every update. Here the
same weights are rebuilt from the trace's recipe, loaded as an official checkpoint, and eventvo's
:class:`~eventvo.vo.Tracker` (the paper preset) is run on the same grids with the same seed.

What must agree exactly: the patch centres of every grid (same generator draws), the edge list of
every update (compared through the trace's sha1 of ``(grid of ii, grid of jj, kk % 96)``) and
the keyframe decisions. Poses can only agree up to floating-point noise that BA amplifies: the
official code itself, run with 2 instead of 1 torch threads, moves by ~1e-3 of the window's
extent; see :data:`END_OF_INIT_TOLERANCE` and :data:`RUN_TOLERANCE`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pytest
import torch

from eventvo.events.calibration import Calibration
from eventvo.vo import Tracker, VOConfig, load_model

REFERENCE = Path(__file__).parents[2] / ".." / "shared" / "reference"
TRACE = REFERENCE / "devo_tracker_trace.npz"
KEYS = Path(__file__).parents[1] / "data" / "devo_checkpoint_keys.txt"

#: Pose tolerances, as the largest camera-centre difference to the official run over the frames
#: both hold, relative to the official window's extent (largest distance between two of its
#: camera centres). The official code differs from itself by ~1e-3 of the extent after the first
#: BA call when only its thread count changes: the seeded weights' confidences make the pose
#: system ill-conditioned (on the official run's first BA inputs a relative 1e-6 change of the
#: weights moves the result by 2.5e-3; float64 against float32 by 1.7e-3), and the noise grows
#: over the run. Measured for eventvo (float32 CPU), largest of the three runs:
#:
#: * END_OF_INIT_TOLERANCE, after the 12 initialisation updates (grid 7): 6.8e-3. With the
#:   training BA's rules instead (depth clamp [1e-3, 10], gate 250 px) it is 6.3e-2, so 0.02
#:   separates the official rules from those with a margin of 3 either way.
#: * RUN_TOLERANCE, every later step and the final trajectory: 0.22 and 0.33, both in kf0, where
#:   the newest frames at grids 29-31 are barely constrained and amplify the noise (eventvo against
#:   itself with 2 instead of 1 torch threads moves there by 2.7e-2, before by 4e-3); kf15 and kf2
#:   stay below 7e-2. The training rules leave the official run by 0.86 (kf15, grid 39) and
#:   1.05 (final trajectory).
END_OF_INIT_TOLERANCE = 0.02
RUN_TOLERANCE = 0.5
INIT_GRID = 7

#: Runs of the trace: (keyframe threshold, the last grid whose keyframe decision and graphs
#: must match). In ``kf2`` the official flow at grid 25 is 1.998 against the threshold 2
#: (eventvo's 2.002 on the same state to float32 noise): that decision is a coin toss of
#: rounding, and after it the graphs legitimately part, so ``kf2`` is compared up to grid 24.
RUNS = {"kf15": (15.0, 39), "kf0": (0.0, 39), "kf2": (2.0, 24)}

#: The tests on the trace: three runs of 40 grids with the paper's network (minutes on a CPU).
on_trace = [
    pytest.mark.slow,
    pytest.mark.skipif(not TRACE.is_file(), reason=f"the official DEVO trace is not available ({TRACE})"),
]


def official_state_dict(keys: Path) -> dict[str, torch.Tensor]:
    """The trace's seeded weights in the official legacy layout (``module.`` prefix, plus
    ``module.update.lmbda``), drawn as ``devo_tracker_trace.md`` prescribes."""
    rng = np.random.default_rng(0)
    state = {}
    for line in keys.read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, shape_text = line.split(" ", 1)
        shape = tuple(int(v) for v in shape_text.strip("()").split(",") if v.strip())
        if key.endswith("weight") and len(shape) >= 2:
            value = rng.standard_normal(shape) / math.sqrt(math.prod(shape[1:]))
        elif key.endswith("weight"):
            value = 1 + 0.1 * rng.standard_normal(shape)
        else:
            value = 0.1 * rng.standard_normal(shape)
        state["module." + key] = torch.from_numpy(value.astype(np.float32))
    state["module.update.lmbda"] = torch.tensor([1e-4])
    return state


def graph_digest(grids: np.ndarray, ii: np.ndarray, jj: np.ndarray, kk: np.ndarray, m: int) -> str:
    """The trace's ``upd_graph`` digest of an edge list: numbering-free (grids, patch index)."""
    data = np.stack([grids[ii], grids[jj], kk % m]).astype(np.int64).tobytes()
    return hashlib.sha1(data).hexdigest()[:16]


@dataclass
class Record:
    """What eventvo's tracker did, in the trace's terms."""

    patches: list[np.ndarray] = field(default_factory=list)  # per grid: (M, 2) patch centres, px
    graphs: list[str] = field(default_factory=list)  # per update: graph digest
    updates: list[dict[int, np.ndarray]] = field(default_factory=list)  # per update: grid -> (7,) w2c
    removed: dict[int, int] = field(default_factory=dict)  # grid being tracked -> removed grid
    windows: list[dict[int, np.ndarray]] = field(default_factory=list)  # per grid: grid -> (7,) w2c
    trajectory: np.ndarray | None = None  # (T, 7) camera-to-world
    reports: list = field(default_factory=list)  # the tracker's reports (failures it caught)


def run_eventvo(trace, weights: Path, keyframe_threshold: float) -> Record:
    """eventvo's tracker on the trace's grids with the set-up its description gives."""
    model, _ = load_model(weights)
    fx, fy, cx, cy = (float(v) for v in trace["intrinsics"])
    calib = Calibration(240, 180, fx, fy, cx, cy)
    config = replace(VOConfig.preset("paper"), motion_probe_px=0.25, keyframe_threshold=keyframe_threshold)
    tracker = Tracker(model, calib, config, seed=int(trace["seed"]))
    rec = Record()
    current = [-1]
    extract, update, set_removed = tracker.source.extract, tracker._update, tracker.history.set_removed

    def recording_extract(*args, **kwargs):
        patches = extract(*args, **kwargs)
        c = patches.shape[-1] // 2
        rec.patches.append(patches[:, :2, c, c].detach().cpu().numpy().copy())
        return patches

    def recording_update(*args, **kwargs):
        g = tracker.graph
        if g.num_edges:
            rec.graphs.append(graph_digest(np.asarray(g.grids), g.ii.cpu().numpy(), g.jj.cpu().numpy(),
                                           g.kk.cpu().numpy(), g.M))
        result = update(*args, **kwargs)
        if g.num_edges:
            rec.updates.append(window_poses(g))
        return result

    def recording_set_removed(grid, *args, **kwargs):
        rec.removed[current[0]] = grid
        return set_removed(grid, *args, **kwargs)

    tracker.source.extract = recording_extract
    tracker._update = recording_update
    tracker.history.set_removed = recording_set_removed
    for k, (t_us, grid) in enumerate(zip(trace["stamps_us"], trace["grids"])):
        current[0] = k
        tracker.track(int(t_us), grid.astype(np.float32))
        rec.windows.append(window_poses(tracker.graph))
    rec.trajectory = tracker.finish().poses
    rec.reports = list(tracker.reports)
    return rec


def window_poses(graph) -> dict[int, np.ndarray]:
    """grid -> (7,) world-to-camera pose of every frame of a patch graph."""
    return {grid: graph.poses[f].cpu().numpy().astype(np.float64) for f, grid in enumerate(graph.grids)}


def centres(w2c: np.ndarray) -> np.ndarray:
    """(..., 3) camera centres of world-to-camera poses (..., 7) ``t q(xyzw)``."""
    t, q = w2c[..., :3], w2c[..., 3:] / np.linalg.norm(w2c[..., 3:], axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    rot = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)
    return -np.einsum("...ji,...j->...i", rot, t)


def extent(points: np.ndarray) -> float:
    """Largest distance between two of the (K, 3) points."""
    return float(np.linalg.norm(points[:, None] - points[None], axis=-1).max())


def pose_differences(trace, run: str, rec: Record) -> np.ndarray:
    """(T,) per grid: the largest camera-centre difference between eventvo's and the official
    window after that step, over the frames both hold, relative to the official window's extent."""
    out = np.zeros(len(rec.windows))
    for k, window in enumerate(rec.windows):
        grids = trace[f"{run}_window_grids"][k]
        poses = trace[f"{run}_window_poses"][k].astype(np.float64)
        held = grids >= 0
        ours = [window.get(int(g)) for g in grids[held]]
        ref = centres(poses[held])
        diffs = [np.linalg.norm(centres(p) - r) for p, r in zip(ours, ref) if p is not None]
        out[k] = max(diffs) / max(extent(ref), 1e-12)
    return out


@pytest.fixture(scope="module")
def trace():
    return np.load(TRACE)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    path = tmp_path_factory.mktemp("devo") / "DEVO.pth"
    torch.save(official_state_dict(KEYS), path)
    return path


@pytest.fixture(scope="module")
def records(trace, weights):
    torch.manual_seed(0)
    return {run: run_eventvo(trace, weights, threshold) for run, (threshold, _) in RUNS.items()}


def test_the_recipe_gives_an_official_checkpoint(tmp_path):
    """The rebuilt weights load as the official legacy layout into the paper-size network."""
    state = official_state_dict(KEYS)
    assert sum(v.numel() for k, v in state.items() if k != "module.update.lmbda") == 3_397_061  # the key list's count
    torch.save(state, tmp_path / "DEVO.pth")
    model, info = load_model(tmp_path / "DEVO.pth")
    assert info["source"] == "official" and info["ignored_keys"] == ["update.lmbda"]
    loaded = model.state_dict()
    assert len(loaded) == len(state) - 1
    assert all(torch.equal(value, state["module." + key]) for key, value in loaded.items())


@pytest.mark.parametrize("run", [pytest.param(run, marks=on_trace) for run in RUNS])
def test_patches_are_the_official_ones(trace, records, run):
    rec = records[run]
    assert len(rec.patches) == len(trace["grids"])
    np.testing.assert_array_equal(np.stack(rec.patches), trace[f"{run}_patches"])


@pytest.mark.parametrize("run", [pytest.param(run, marks=on_trace) for run in RUNS])
def test_edge_lists_are_the_official_ones(trace, records, run):
    last = RUNS[run][1]
    upd_grid = trace[f"{run}_upd_grid"]
    # the updates up to the last compared grid (the 12 final ones only when every grid is)
    count = int(np.sum((upd_grid >= 0) & (upd_grid <= last))) + (12 if last == len(trace["grids"]) - 1 else 0)
    assert count > 12
    assert records[run].graphs[:count] == list(trace[f"{run}_upd_graph"][:count])


@pytest.mark.parametrize("run", [pytest.param(run, marks=on_trace) for run in RUNS])
def test_keyframe_decisions_are_the_official_ones(trace, records, run):
    last = RUNS[run][1]
    removed = trace[f"{run}_kf_removed"]
    official = {k: int(trace[f"{run}_kf_candidate"][k]) for k in range(last + 1) if removed[k]}
    ours = {k: g for k, g in records[run].removed.items() if k <= last}
    assert ours == official


@pytest.mark.parametrize("run", [pytest.param(run, marks=on_trace) for run in RUNS])
def test_poses_follow_the_official_ones(trace, records, run):
    last = RUNS[run][1]
    rec = records[run]
    diffs = pose_differences(trace, run, rec)[: last + 1]
    assert np.isfinite(diffs).all()
    assert diffs[INIT_GRID] < END_OF_INIT_TOLERANCE
    assert diffs.max() < RUN_TOLERANCE
    if last == len(trace["grids"]) - 1:
        ours = rec.trajectory[:, :3]
        ref = trace[f"{run}_trajectory_c2w"][:, :3].astype(np.float64)
        assert np.linalg.norm(ours - ref, axis=-1).max() < RUN_TOLERANCE * extent(ref)
    # the official tracker has no failure detection: eventvo's must not have fired either
    assert [r for r in rec.reports if r.grid <= last] == []
