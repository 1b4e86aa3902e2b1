"""CPU-time profile of a training step against the nets alone (torch.profiler, one thread).

    python benchmarks/profile_step.py

Compares the self-CPU totals of a full step (nets + loss + backward) and of the nets with a trivial loss on the
same batch (minimum of four profiled runs each), then lists the operators whose CPU time differs most: what the
loss and its warps cost, by kernel. One thread, so that thread scheduling on a shared machine does not blur it.
"""
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.config import compose

torch.set_num_threads(1)
cfg = compose(["paths.output_dir=/tmp/ps", "data.num_workers=0"])
dm = instantiate(cfg.data); dm.setup("fit")
model = instantiate(cfg.model, loss=instantiate(cfg.loss))
batch = next(iter(dm.train_dataloader()))
def step(trivial):
    pred = model.predict_geometry(batch)
    if trivial:
        loss = sum(x.mean() for v in pred.values() for x in (v if isinstance(v, list) else [v]))
    else:
        loss = model.compute_loss(batch, pred).total
    loss.backward()
for t in (False, True, False, True):
    s=time.perf_counter(); step(t); print("trivial" if t else "full", time.perf_counter()-s)
with torch.profiler.profile() as p:
    step(False)
print(p.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))

res = {True: [], False: []}
for i in range(4):
    for t in (False, True):
        with torch.profiler.profile() as p:
            step(t)
        res[t].append(sum(e.self_cpu_time_total for e in p.key_averages()) / 1e6)
print("profiled self-CPU totals: full", [round(x,2) for x in res[False]], "trivial", [round(x,2) for x in res[True]])
print("min full/trivial", min(res[False]) / min(res[True]))
def table(t):
    best=None
    for i in range(3):
        with torch.profiler.profile() as p:
            step(t)
        d = {e.key: e.self_cpu_time_total/1e3 for e in p.key_averages()}
        if best is None or sum(d.values()) < sum(best.values()): best = d
    return best
f, tr = table(False), table(True)
diff = sorted(((f.get(k,0)-tr.get(k,0)), k) for k in set(f)|set(tr))[::-1][:15]
for d,k in diff: print(f"{k:45s} {d:8.1f} ms")
