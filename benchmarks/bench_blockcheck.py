"""Cost of the block checks (cosim.engine.step.blockcheck): paper_fig5 for 3 s, guarded vs. unguarded,
alternating.

Run: .venv/bin/python benchmarks/bench_blockcheck.py
"""
import tempfile

import cosim.engine.step.plan as plan_mod
from cosim.engine.model.scenario import load_scenario
from cosim.engine.run import run_scenario

orig = plan_mod.guard
def off(plan, a, b): return a, b
res = {"guarded": [], "unguarded": []}
for _rep in range(3):
    for name, g in (("guarded", orig), ("unguarded", off)):
        plan_mod.guard = g
        sc = load_scenario("scenarios/paper_fig5.toml").set("run.stop", 3.0)
        with tempfile.TemporaryDirectory() as d:
            r = run_scenario(sc, out_dir=d)
        res[name].append(r.wall_time / r.steps * 1e6)
for k, v in res.items():
    print(k, "us/step min", round(min(v), 3), [round(x, 3) for x in v])
print("ratio guarded/unguarded (min):", round(min(res["guarded"]) / min(res["unguarded"]), 4))
