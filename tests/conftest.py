import os

import pytest

os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")

import sandbox


@pytest.fixture(scope="session")
def integrator_names():
    return sandbox.integrators()


def pytest_generate_tests(metafunc):
    # parametrise over the registry, so a new integrator is tested the moment it is registered
    if "integrator" in metafunc.fixturenames:
        metafunc.parametrize("integrator", sandbox.integrators())
