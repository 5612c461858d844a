"""Fixed-seed reference runs, to show a refactor changes no result.

    python benchmarks/reference_runs.py OUT.npz              # write this checkout's runs
    python benchmarks/reference_runs.py OUT.npz --against OLD.npz   # and print the largest difference per run

Run it in two checkouts (e.g. `git worktree add /tmp/old REV` and `PYTHONPATH=/tmp/old python ...`):
a pid and an nmpc run under `paper` (20 s, seed 3; states, thrusts, measurement, environment
columns) and 50 random-thrust steps of 5 (or 3, with lag) vessels on the numpy and compiled backends.
"""
import sys, numpy as np
from asvctl.controllers import make_controller
from asvctl.evaluate import run_tracking
from asvctl.trajectories import make_trajectory
from asvctl.sim import Simulator
from asvctl.disturbances import SCENARIOS
from asvctl.model import VesselParams
out = {}
for c in ("pid", "nmpc"):
    log = run_tracking(make_controller(c), make_trajectory("sinusoid"), scenario="paper", seed=3, duration=20)
    out[c] = log.data[["x","y","psi","u","v","r","f1","f2","f3","f4","x_meas","tau_env_x","tau_env_n","current_u"]].to_numpy()
for backend in ("numpy", "compiled"):
    sim = Simulator(VesselParams(thrust_lag=0.0), SCENARIOS["paper"], n=5, backend=backend)
    sim.reset(np.zeros(6), 7)
    rng = np.random.default_rng(0)
    st = []
    for k in range(50):
        sim.step(rng.uniform(-6, 6, (5, 4))); st.append(sim.state); st.append(sim.measure())
    out["sim_"+backend] = np.array(st)
sim = Simulator(VesselParams(thrust_lag=0.3), SCENARIOS["paper"], n=3)
sim.reset(np.zeros(6), 7); rng = np.random.default_rng(0); st=[]
for k in range(50):
    sim.step(rng.uniform(-6, 6, (3, 4))); st.append(sim.state)
out["sim_lag"] = np.array(st)
np.savez(sys.argv[1], **out)
if len(sys.argv) > 3 and sys.argv[2] == "--against":
    old = np.load(sys.argv[3])
    for k in old.files:
        print(k, float(np.abs(old[k] - out[k]).max()))
