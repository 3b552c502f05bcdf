"""Record reference traces of the pre-fidelity simulator (ideal behaviour)."""
import sys, numpy as np, agents
from lanenav_gym.sim import BatchSim, SimConfig

CASES = {
    "monza_thesis": (dict(track="monza", target_speed=2.0), 400),
    "monza_lat_noise": (dict(track="monza", target_speed=1.5, start_offset_m=0.3, start_heading_rad=0.1,
                             robot=dict(latency_steps=2, wheel_noise_std_mps=0.05)), 300),
    "vision_classical": (dict(track="monza", mode="vision", perception="classical", target_speed=1.5), 12),
}

def run(name, kw, steps, make=None):
    cfg = SimConfig.from_dict(kw) if make is None else make(kw)
    sim = BatchSim(cfg, 2)
    sim.seed(7)
    obs = sim.reset()
    pol = agents.make("thesis", dt=cfg.dt)
    pol.reset()
    out = {"pose": [], "obs": [], "reward": []}
    for _ in range(steps):
        obs, r, te, tr, info = sim.step(pol.act(obs))
        out["pose"].append(sim.pose.copy()); out["obs"].append(obs.copy()); out["reward"].append(r.copy())
    return {f"{name}/{k}": np.asarray(v) for k, v in out.items()}

if __name__ == "__main__":
    res = {}
    for name, (kw, steps) in CASES.items():
        res.update(run(name, kw, steps))
    np.savez_compressed(sys.argv[1], **res)
