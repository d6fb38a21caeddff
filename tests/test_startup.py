"""Start-up cost: a process that runs one kernel episode and summarises it imports
neither torch._dynamo (built by the first torch.optim.Optimizer) nor scipy (1-3 s each on this
machine, paid by every sweep worker and every CLI run)."""

import subprocess
import sys

CODE = """
import sys
import acship
from acship.fused.build import build
assert build() is not None, "the kernel did not build"
cfg = acship.load_config("research/configs/case2_actdc.toml", ["sim.duration=0.2"], batch=2)
res = acship.simulate(cfg)
assert res.extra.get("learner_implementation") == "fused", res.extra
heavy = sorted(m for m in ("torch._dynamo", "scipy", "scipy.stats") if m in sys.modules)
print("HEAVY", heavy)
"""


def test_a_kernel_run_imports_no_dynamo_and_no_scipy(lib):
    """Needs the kernel (the ``lib`` fixture: built in this process's cache, which the child shares):
    without one the eager path runs, which builds optimizers."""
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "HEAVY []" in out.stdout, out.stdout + out.stderr
