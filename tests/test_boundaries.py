import subprocess
import sys


def test_sim_never_imports_torch():
    code = ("import sys, colson.sim.env, colson.sim.crowd, colson.sim.check, colson.eval.rollouts; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
