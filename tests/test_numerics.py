import subprocess
import sys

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


def test_a_capped_process_sets_at_most_its_cap_whatever_a_stage_asks_for():
    # In a fresh process: the cap stays for the process's life.
    code = (
        "import torch\n"
        "from mrdiff.numerics import cap_torch_threads\n"
        "cap_torch_threads(1)\n"
        "torch.set_num_threads(2)\n"  # what the diffusion and planning stages ask for
        "print(torch.get_num_threads())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "1"
