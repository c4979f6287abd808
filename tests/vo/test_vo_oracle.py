"""The oracle update source (exact flow) and its diagnostics subclass (fixed per-edge errors)."""

from __future__ import annotations

import pytest
import torch

from eventvo.vo import OracleSource
from eventvo.vo.sources import Edges
from perturbed_oracle import PerturbedOracle

from vo_fixtures import rendered_sequence

CAPACITY, PATCHES = 4, 64


@pytest.fixture(scope="module")
def seq():
    return rendered_sequence("fast_handheld", duration_s=0.3, width=64, height=48, seed=0)


def _source(seq, **errors) -> tuple[OracleSource, torch.Generator]:
    source = (PerturbedOracle if errors else OracleSource)(seq.times, seq.inv_depth, seq.poses, **errors)
    intr = torch.tensor([seq.calib.fx, seq.calib.fy, seq.calib.cx, seq.calib.cy]) / 4
    source.reset(CAPACITY, PATCHES, intr, (seq.calib.height, seq.calib.width))
    g = torch.Generator().manual_seed(0)
    for slot in range(3):
        source.extract(seq.voxels[slot], int(seq.times[slot + 1]), slot, g)
    return source, g


def _edges(src: int, dst: int) -> tuple[Edges, torch.Tensor]:
    n = torch.full((PATCHES,), src)
    m = torch.full((PATCHES,), dst)
    patch = torch.arange(PATCHES)
    edges = Edges(ii=n, jj=m, kk=src * PATCHES + patch, src_slot=n, dst_slot=m, patch=patch)
    return edges, torch.zeros(PATCHES, 3, 3, 2)


def _delta(source: OracleSource, src: int, dst: int) -> torch.Tensor:
    edges, coords = _edges(src, dst)
    _, delta, weight = source.update(torch.zeros(PATCHES, 0), coords, edges)
    assert torch.equal(weight, torch.ones_like(weight))
    return delta


def test_errors_are_fixed_per_edge_and_have_the_requested_spread(seq):
    exact, _ = _source(seq)
    noisy, _ = _source(seq, noise_px=0.5)
    error = _delta(noisy, 0, 2) - _delta(exact, 0, 2)
    torch.testing.assert_close(_delta(noisy, 0, 2) - _delta(exact, 0, 2), error)  # the same every update
    assert 0.35 < float(error.std()) < 0.65
    other = _delta(noisy, 1, 2) - _delta(exact, 1, 2)
    assert not torch.allclose(other, error)  # each edge its own


def test_a_new_frame_gets_new_errors_and_outliers_stay_in_range(seq):
    noisy, g = _source(seq, outlier_rate=1.0, outlier_px=3.0)
    exact, _ = _source(seq)
    before = _delta(noisy, 0, 2) - _delta(exact, 0, 2)
    assert float(before.abs().max()) <= 3.0 and float(before.abs().mean()) > 1.0  # uniform in +-3
    noisy.extract(seq.voxels[2], int(seq.times[3]), 2, g)  # the same frame again: edges 0 -> 2 are new
    after = _delta(noisy, 0, 2) - _delta(exact, 0, 2)
    assert not torch.allclose(after, before)


def test_invalid_error_settings_are_refused(seq):
    with pytest.raises(ValueError, match="outlier_rate"):
        PerturbedOracle(seq.times, seq.inv_depth, seq.poses, outlier_rate=1.5)


def test_observed_patches_get_the_revisions_of_the_oracles_own(seq):
    """Patches chosen elsewhere and given to observe() get the same true revisions as the
    oracle's own patches at those centres; a centre that sees no surface gets weight 0."""
    intr = torch.tensor([seq.calib.fx, seq.calib.fy, seq.calib.cx, seq.calib.cy]) / 4
    size = (seq.calib.height, seq.calib.width)
    own = OracleSource(seq.times, seq.inv_depth, seq.poses)
    own.reset(CAPACITY, PATCHES, intr, size)
    g = torch.Generator().manual_seed(0)
    centres = [own.extract(seq.voxels[s], int(seq.times[s + 1]), s, g)[:, :2, 1, 1].double().numpy() for s in range(3)]
    holed = seq.inv_depth.copy()
    x, y = (4 * centres[0][0]).astype(int)
    holed[1, y, x] = 0.0  # slot 0's first patch (depth map 1) sees no surface, and any drawn at its pixel too
    hole = torch.from_numpy((centres[0] == centres[0][0]).all(axis=-1))
    for inv_depth, blind in [(seq.inv_depth, False), (holed, True)]:
        other = OracleSource(seq.times, inv_depth, seq.poses)
        other.reset(CAPACITY, PATCHES, intr, size)
        for slot in range(3):
            other.observe(int(seq.times[slot + 1]), slot, centres[slot], g)
        edges, coords = _edges(0, 2)
        _, delta, weight = other.update(torch.zeros(PATCHES, 0), coords, edges)
        _, own_delta, _ = own.update(torch.zeros(PATCHES, 0), coords, edges)
        seen = ~hole if blind else torch.ones(PATCHES, dtype=torch.bool)
        torch.testing.assert_close(delta[seen], own_delta[seen])
        assert weight[seen].eq(1).all() and weight[~seen].eq(0).all() and delta[~seen].eq(0).all()
        if not blind:
            torch.testing.assert_close(_delta(other, 2, 1), _delta(own, 2, 1))


def test_capture_range_leaves_far_edges_unrevised_and_unweighted(seq):
    """Edges starting further than capture_px from the truth get no revision and weight 0; the
    rest get the exact revision with weight 1."""
    exact, _ = _source(seq)
    edges, coords = _edges(0, 2)
    _, truth, _ = exact.update(torch.zeros(PATCHES, 0), coords, edges)
    distance = truth.norm(dim=-1)
    capture = float(distance.median())
    capped, _ = _source(seq, capture_px=capture)
    _, delta, weight = capped.update(torch.zeros(PATCHES, 0), coords, edges)
    near = distance <= capture
    assert near.any() and (~near).any()
    assert torch.equal(delta[near], truth[near]) and torch.equal(weight[near], torch.ones_like(weight[near]))
    assert not delta[~near].any() and not weight[~near].any()
    with pytest.raises(ValueError, match="capture_px"):
        PerturbedOracle(seq.times, seq.inv_depth, seq.poses, capture_px=0.0)


def test_far_weight_and_exact_frames(seq):
    """Beyond the reach, edges keep their position with far_weight; with exact_frames K the reach
    (and the errors) apply only from the (K+1)-th grid on."""
    exact, _ = _source(seq)
    edges, coords = _edges(0, 2)
    _, truth, _ = exact.update(torch.zeros(PATCHES, 0), coords, edges)
    capture = float(truth.norm(dim=-1).median())
    far = truth.norm(dim=-1) > capture
    soft, _ = _source(seq, capture_px=capture, far_weight=0.1)
    _, delta, weight = soft.update(torch.zeros(PATCHES, 0), coords, edges)
    assert not delta[far].any() and torch.allclose(weight[far], torch.full_like(weight[far], 0.1))
    late, g = _source(seq, capture_px=capture, noise_px=0.5, exact_frames=3)
    assert late.frames_seen == 3  # _source extracts 3 grids
    _, delta, weight = late.update(torch.zeros(PATCHES, 0), coords, edges)
    assert torch.equal(delta, truth) and torch.equal(weight, torch.ones_like(weight))
    late.extract(seq.voxels[3], int(seq.times[4]), 3, g)
    _, delta, weight = late.update(torch.zeros(PATCHES, 0), coords, edges)
    assert not weight[far].any() and not torch.allclose(delta[~far], truth[~far])
    with pytest.raises(ValueError, match="far_weight"):
        PerturbedOracle(seq.times, seq.inv_depth, seq.poses, far_weight=2.0)


def test_the_perturbed_oracle_without_errors_is_the_exact_one(seq):
    exact, _ = _source(seq)
    plain, _ = _source(seq, noise_px=0.0)
    assert isinstance(plain, PerturbedOracle)
    for src, dst in [(0, 2), (1, 0), (2, 1)]:
        assert torch.equal(_delta(plain, src, dst), _delta(exact, src, dst))
