"""The loop's warm-up (``Runtime.open``) meets every compiled kernel a tick uses.

Loading a kernel from numba's cache takes 0.1–0.5 s on a busy machine, compiling it on a
fresh one seconds: a kernel first met inside the loop (the per-sample std's weights and
the Jacobian refresh test, at the first contact) made a 1.2–1.7 s tick on a fresh
machine, and the watchdog tripped. The check runs in a fresh interpreter: in this one,
other tests have met the kernels already.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

SCRIPT = """
import json, sys
import numba
from cathsense.runtime.system import build_sim_system

def kernels():
    out = {}
    for name, mod in list(sys.modules.items()):
        if not name.startswith("cathsense"):
            continue
        for attr, obj in list(vars(mod).items()):
            if isinstance(obj, numba.core.registry.CPUDispatcher):
                out[f"{obj.py_func.__module__}.{obj.__name__}"] = len(obj.signatures)
    return out

s = build_sim_system(
    scene="disengage", master="script", script=sys.argv[1], realtime=True, record=sys.argv[2]
)
try:
    s.runtime.open()
    before = kernels()
    s.runtime.run_for(1.5)
    after = kernels()
    summary = s.runtime.summary()
finally:
    s.close()
new = {k: n for k, n in after.items() if n > before.get(k, 0)}
print(json.dumps({"new": new, "contact": summary["contact_ticks_per_unit"]}))
"""

# pressed into the tissue from the start, then backed off: onset, tracking and release
MASTER = """t_s,mode,unit,alpha_deg,beta_deg,clutch,estop
0.0,joint,3,90,30,1,0
0.8,joint,3,90,30,1,0
1.2,joint,3,225,45,1,0
"""


def test_no_kernel_is_first_met_inside_the_loop(tmp_path: Path) -> None:
    master = tmp_path / "m.csv"
    master.write_text(MASTER)
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[2] / "src"))
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(master), str(tmp_path / "r.mcap")],
        capture_output=True, text=True, timeout=300, env=env, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["contact"]["3"] > 0, result  # the run met a contact
    assert result["new"] == {}, f"kernels first met inside the loop: {result['new']}"
