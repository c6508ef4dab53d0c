"""One control process per rig: a second holder is refused and told who holds it."""

import os
import subprocess
import sys

import pytest

from app.rig.emulator_process import REPO
from app.rig.lock import RigBusy, acquire_rig_lock, canonical_address, check_rig_free

HOLDER = """
import sys, time
from app.rig.lock import acquire_rig_lock
lock = acquire_rig_lock(sys.argv[1])
print("held", flush=True)
time.sleep(120)
"""


def test_a_second_process_is_refused_naming_the_holder_until_the_holder_dies(runtime_dir):
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLDER, "127.0.0.1:5020"],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(RigBusy) as busy:
            acquire_rig_lock("localhost:5020")  # the same rig by another name
        assert f"pid {holder.pid}" in str(busy.value) and "127.0.0.1:5020" in str(busy.value)
        assert busy.value.holder["pid"] == holder.pid
        # the web process's check before a control process is started says the same, and takes nothing
        with pytest.raises(RigBusy, match=f"pid {holder.pid}"):
            check_rig_free("127.0.0.1:5020")
    finally:
        holder.kill()  # a crash, not a clean release
        holder.wait(10)
    check_rig_free("127.0.0.1:5020")  # free, and still free after the check: the next acquire gets it
    with acquire_rig_lock("127.0.0.1:5020") as lock:
        assert lock.held
    assert not lock.held


def test_the_same_process_cannot_take_a_rig_twice_and_other_rigs_are_independent(runtime_dir):
    first = acquire_rig_lock("127.0.0.1:5020")
    try:
        with pytest.raises(RigBusy, match=f"pid {os.getpid()}"):
            acquire_rig_lock("127.0.0.1:5020")
        with acquire_rig_lock("127.0.0.1:5021"):
            pass
    finally:
        first.release()
    acquire_rig_lock("127.0.0.1:5020").release()


def test_addresses_are_canonical_and_checked():
    assert canonical_address("localhost:502") == "127.0.0.1:502"
    with pytest.raises(ValueError):
        canonical_address("plc-without-port")
