"""Vision obstacle measurement (docs/obstacles.md): thesis + cbf on seeded mixed layouts, vision mode.

Usage: PYTHONPATH=. python docs/results/obstacles/vision/measure.py OUT.json detect|truth EPISODES_PER_BATCH BATCHES
(rows seeded 0 .. EPISODES_PER_BATCH * BATCHES - 1, as one batch of that size would be)."""
import json, sys, time
from lanenav_gym.commands.obstacles import _cell, summarise
from lanenav_gym.envs.lanenav import make_config
from lanenav_gym.sim import SimConfig
from lanenav_gym.commands.common import load_track
out = sys.argv[1]; sensor = sys.argv[2]; per = int(sys.argv[3]); nb = int(sys.argv[4])
track = load_track("ai-formula")
base = SimConfig(track=track, mode="vision", perception="net", target_speed=2.0, v_min=0.0)
cfg = make_config(base, obstacles="mixed", obstacle_sensor=sensor)
allm = []
for b in range(nb):
    t0 = time.time()
    m, pol = _cell("thesis", cfg, "cbf", per, b * per)
    allm += m
    row = {"scenario": "mixed", "controller": "thesis", "filter": "cbf", "obstacle_sensor": sensor,
           "seeds": [0, len(allm) - 1], **summarise(allm, [])}
    json.dump({"row": row, "metrics": allm}, open(out, "w"), default=float, indent=1)
    print(b, time.time() - t0, row, flush=True)
