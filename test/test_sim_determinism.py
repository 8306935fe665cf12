"""One seed, one bag: the simulator's bytes do not depend on whether torch imports or on the
number of BLAS threads.  Each variant runs in a fresh interpreter (torch blocked by a
``sys.modules['torch'] = None`` entry, so any ``import torch`` raises ImportError) and prints the
SHA-256 of the bag's ADC frames, read back with the package's reader."""

import json
import os
import subprocess
import sys

import pytest

SCRIPT = r"""
import hashlib, json, sys, tempfile
block, threads = sys.argv[1] == "block", int(sys.argv[2])
if block:
    sys.modules["torch"] = None  # import torch -> ImportError
else:
    import torch
    torch.set_num_threads(threads)
from threadpoolctl import threadpool_limits
from radar_repr_ros.bag.reader import RadarBagReader
from radar_repr_ros.sim.generate import simulate_bag
with tempfile.TemporaryDirectory() as tmp, threadpool_limits(threads):
    simulate_bag("wall", 2, 2, tmp + "/bag")
    h = hashlib.sha256()
    with RadarBagReader(tmp + "/bag") as reader:
        recipe = reader.scene["generator"]
        for stamp, iq in reader.iter_frames(complex_=False):
            h.update(str(stamp).encode())
            h.update(iq.tobytes())
torch_loaded = "torch" in sys.modules and sys.modules["torch"] is not None
print(json.dumps({"sha256": h.hexdigest(), "torch_loaded": torch_loaded, "recipe": recipe}))
"""


def _run(block: bool, threads: int) -> dict:
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS=str(threads))
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, "block" if block else "torch", str(threads)],
        check=True,
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_same_bytes_with_and_without_torch_and_for_1_or_2_threads():
    blocked = _run(block=True, threads=1)
    with_torch = _run(block=False, threads=2)
    assert not blocked["torch_loaded"] and with_torch["torch_loaded"]
    assert blocked["sha256"] == with_torch["sha256"]
    assert blocked["recipe"]["realism"] == "lab" and blocked["recipe"]["synthesis"].startswith(
        "gridded; numpy"
    )
