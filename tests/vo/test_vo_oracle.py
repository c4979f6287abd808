"""The oracle update source: exact flow, and the fixed per-edge errors it can add."""

from __future__ import annotations

import pytest
import torch

from eventvo.vo import OracleSource
from eventvo.vo.sources import Edges

from vo_fixtures import rendered_sequence

CAPACITY, PATCHES = 4, 64


@pytest.fixture(scope="module")
def seq():
    return rendered_sequence("fast_handheld", duration_s=0.3, width=64, height=48, seed=0)


def _source(seq, **errors) -> tuple[OracleSource, torch.Generator]:
    source = OracleSource(seq.times, seq.inv_depth, seq.poses, **errors)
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
        OracleSource(seq.times, seq.inv_depth, seq.poses, outlier_rate=1.5)
