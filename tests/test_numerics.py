import torch

from mrdiff.numerics import flush_subnormals, torch_threads


def test_subnormals_are_flushed_to_zero_and_normal_floats_kept():
    # The stages leave the setting on, as a process running them would have it.
    flush_subnormals()
    assert (torch.tensor([1e-39]) * 1.0).item() == 0.0  # a float32 subnormal
    assert torch.exp(torch.tensor([-88.5])).item() == 0.0  # e^-88.5 would be subnormal
    assert torch.exp(torch.tensor([-87.0])).item() > 0.0  # e^-87 is a normal float32
    assert (torch.tensor([1.2e-38]) * 1.0).item() > 0.0  # the smallest normal float32


def test_torch_threads_restores_the_count():
    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
