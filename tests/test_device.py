import pytest
import torch

from eventvo import ConfigError
from eventvo.device import resolve_device


def test_specs_resolve_to_torch_devices():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")


def test_bad_specs_name_the_option():
    with pytest.raises(ConfigError, match=r"^--device: unknown device 'tpu'"):
        resolve_device("tpu", "--device")


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_cuda_is_an_error():
    with pytest.raises(ConfigError, match=r"^run.device is 'cuda:1' but CUDA is not available"):
        resolve_device("cuda:1", "run.device", index=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_plain_cuda_takes_the_given_index():
    assert resolve_device("cuda", index=0) == torch.device("cuda", 0)
    assert resolve_device("cuda") == torch.device("cuda")
