"""Backend selection: 'gpu' falls back to the CPU with a warning, a named GPU backend that is missing is an error.

Each case runs in a fresh process with the Vulkan loader pointed at no driver, so the
machine looks like one without any GPU runtime.
"""

import os
import subprocess
import sys

import pytest

PROBE = """
import warnings, sandbox
warnings.simplefilter("always")
try:
    print("backend", sandbox.init({arch!r}))
    sim = sandbox.Simulation({{"dt": 0.01, "bodies": [{{"type": "particles", "particles": [{{"position": [0, 0, 0]}}]}}]}},
                             arch={arch!r})
    sim.step(100)
    print("fell", round(sim.positions()[0, 1], 3))
except sandbox.BackendError as exc:
    print("error", exc)
"""


def probe(arch):
    env = {**os.environ, "VK_ICD_FILENAMES": "/nonexistent/icd.json", "CUDA_VISIBLE_DEVICES": ""}
    out = subprocess.run([sys.executable, "-c", PROBE.format(arch=arch)], capture_output=True, text=True,
                         env=env, timeout=300)
    assert "Traceback" not in out.stderr, out.stderr
    return out.stdout, out.stderr


def test_gpu_falls_back_to_the_cpu_with_a_warning_and_runs():
    stdout, stderr = probe("gpu")
    assert "backend x64" in stdout or "backend arm64" in stdout
    assert "no GPU backend (CUDA, Vulkan, Metal) is available; running on the CPU" in stderr
    assert "fell -4.954" in stdout   # symplectic Euler free fall: -g dt^2 n (n + 1) / 2 after 100 steps


@pytest.mark.parametrize("arch,hint", [("vulkan", "apt-get install mesa-vulkan-drivers libvulkan1"),
                                       ("cuda", "")])
def test_a_missing_named_backend_is_a_clear_error(arch, hint):
    stdout, _ = probe(arch)
    assert f"error the {arch} backend is not available on this machine." in stdout
    assert hint in stdout


KEEPS = """
import sandbox
from sandbox import runtime
sim = sandbox.Simulation({"dt": 0.01, "bodies": [{"type": "particles", "particles": [{"position": [0, 0, 0]}]}]})
sim.step(50)
generation = runtime.generation
try:
    sandbox.init(ARCH)
except sandbox.BackendError as exc:
    print("error", exc)
sim.step(50)
print("kept", runtime.current(), runtime.generation == generation, round(sim.positions()[0, 1], 3))
"""


@pytest.mark.parametrize("arch", ["cuda", "vulkan"])
def test_a_failed_backend_init_leaves_the_running_simulations_working(arch):
    env = {**os.environ, "VK_ICD_FILENAMES": "/nonexistent/icd.json", "CUDA_VISIBLE_DEVICES": ""}
    out = subprocess.run([sys.executable, "-c", KEEPS.replace("ARCH", repr(arch))], capture_output=True, text=True,
                         env=env, timeout=300)
    assert "Traceback" not in out.stderr, out.stderr
    assert f"error the {arch} backend is not available on this machine." in out.stdout
    # 100 steps of symplectic Euler free fall, as if nothing had been asked in between
    assert "kept ('cpu', 'f32') True -4.954" in out.stdout, out.stdout
