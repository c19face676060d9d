import os

import pytest

os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")

import sandbox


@pytest.fixture(autouse=True)
def _isolated_plugins():
    """A plugin a test registers is forgotten after it, so tests may reuse names (like 'ralston')."""
    from sandbox.testing import isolated_plugins

    with isolated_plugins():
        yield


@pytest.fixture(scope="session")
def integrator_names():
    return sandbox.integrators()


def pytest_generate_tests(metafunc):
    # parametrise over the registry, so a new integrator is tested the moment it is registered
    if "integrator" in metafunc.fixturenames:
        metafunc.parametrize("integrator", sandbox.integrators())


@pytest.fixture(params=["fused", "python"])
def step_path(request, monkeypatch):
    """Run a test on the compiled step and on the Python-level slow path."""
    monkeypatch.setattr(sandbox.Simulation, "default_fused", request.param == "fused")
    return request.param
