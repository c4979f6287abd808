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


def test_the_kernels_import_nothing_of_eventvo_above_the_base():
    """The kernels package is a base layer: every layer may call it, so it may not import them."""
    import ast
    from pathlib import Path

    import eventvo.kernels

    base = {"errors", "config", "lazy", "fileio", "rigid", "trajectory", "device", "progress", "memory", "kernels"}
    folder = Path(eventvo.kernels.__file__).parent
    for path in folder.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level >= 2:
                assert (node.module or "").split(".")[0] in base, f"{path.name} imports ..{node.module}"
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("eventvo"):
                assert node.module.split(".")[1] in base, f"{path.name} imports {node.module}"
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("eventvo") for a in node.names), path.name
