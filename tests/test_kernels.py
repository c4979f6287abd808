import torch

from eventvo.kernels import numba_applies


def test_numba_applies_to_cpu_tensors_of_one_allowed_dtype_without_gradient():
    a, b = torch.zeros(3), torch.ones(2)
    assert numba_applies(a, b)
    assert not numba_applies(a, b.double())  # mixed dtypes
    assert not numba_applies(a.double())  # float64 not allowed by default
    assert numba_applies(a.double(), dtypes=(torch.float32, torch.float64))
    grad = torch.zeros(3, requires_grad=True)
    assert not numba_applies(a, grad)
    with torch.no_grad():
        assert numba_applies(a, grad)  # no graph is recorded, so no gradient is needed
