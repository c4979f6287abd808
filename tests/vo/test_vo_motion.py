"""The motion model against matrix computations."""

from __future__ import annotations

import numpy as np
import torch

from eventvo.geometry import se3_exp, se3_from_matrix, se3_to_matrix
from eventvo.vo import predict_pose, relative_pose


def test_damped_linear_repeats_a_damped_motion():
    before = se3_exp(torch.tensor([0.1, -0.2, 0.3, 0.05, 0.1, -0.02], dtype=torch.float64))
    step = torch.tensor([0.2, 0.1, -0.1, 0.03, -0.04, 0.08], dtype=torch.float64)
    m_step = se3_to_matrix(se3_exp(step)).numpy()
    last_m = m_step @ se3_to_matrix(before).numpy()
    last = se3_from_matrix(torch.from_numpy(last_m))
    full = se3_to_matrix(predict_pose(last, before, "damped_linear", 1.0)).numpy()
    np.testing.assert_allclose(full, m_step @ last_m, atol=1e-10)  # damping 1: constant velocity
    half = se3_to_matrix(predict_pose(last, before, "damped_linear", 0.5)).numpy()
    half_step = se3_to_matrix(se3_exp(0.5 * step)).numpy()
    np.testing.assert_allclose(half, half_step @ last_m, atol=1e-10)
    np.testing.assert_allclose(predict_pose(last, before, "static", 0.5).numpy(), last.numpy())
    np.testing.assert_allclose(predict_pose(last, None, "damped_linear", 0.5).numpy(), last.numpy())


def test_relative_pose():
    a = se3_exp(torch.tensor([0.3, 0.1, -0.2, 0.1, 0.2, 0.3], dtype=torch.float64))
    b = se3_exp(torch.tensor([-0.1, 0.4, 0.2, -0.2, 0.1, 0.0], dtype=torch.float64))
    want = se3_to_matrix(a).numpy() @ np.linalg.inv(se3_to_matrix(b).numpy())
    np.testing.assert_allclose(se3_to_matrix(relative_pose(a, b)).numpy(), want, atol=1e-12)
