import pytest
import torch

from mrdiff.numerics import subnormals_flushed, torch_threads


def test_subnormals_are_flushed_inside_and_kept_outside():
    tiny = torch.tensor([1e-39], dtype=torch.float32)  # a float32 subnormal
    assert (tiny * 1.0).item() > 0
    with subnormals_flushed():
        assert (tiny * 1.0).item() == 0.0
        assert torch.exp(torch.tensor([-88.5])).item() == 0.0  # e^-88.5 is subnormal
    assert (tiny * 1.0).item() > 0


def test_subnormals_are_kept_again_after_an_error():
    tiny = torch.tensor([1e-39], dtype=torch.float32)
    with pytest.raises(RuntimeError), subnormals_flushed():
        raise RuntimeError("a failing stage")
    assert (tiny * 1.0).item() > 0


def test_torch_threads_restores_the_count():
    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
