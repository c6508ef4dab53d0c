from tests.app.rig.conftest import emulator, runtime_dir  # noqa: F401 (the same fixtures for the driver's tests)
