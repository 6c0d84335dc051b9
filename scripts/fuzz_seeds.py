#!/usr/bin/env python3
"""Writes the seed corpus of the fuzz targets into tests/fuzz/corpus/ (run from anywhere; the
files are committed, so this is needed only when the examples or the cases below change).

Seeds: every example model; every example request with its model inline; and every hostile case
of issue #17 (overflowing grids, huge element counts, device files, degenerate grids, parameters
beyond double precision), so that the fuzzers start from the inputs that once broke flexinv."""
import os
import pathlib
import yaml

root = pathlib.Path(__file__).resolve().parent.parent
out = root / "tests" / "fuzz" / "corpus"
models = {p.stem: yaml.safe_load(p.read_text()) for p in sorted((root / "examples/models").glob("*.yaml"))}
requests = {}
for p in sorted((root / "examples/requests").glob("*.yaml")):
    r = yaml.safe_load(p.read_text())
    if isinstance(r.get("model"), str):
        r["model"] = models[pathlib.Path(r["model"]).stem]
    requests[p.stem] = r


def write(target, name, doc):
    d = out / target
    d.mkdir(parents=True, exist_ok=True)
    text = doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False)
    (d / name).write_text(text)


for n, m in models.items():
    write("fuzz_model", n, m)
base = models["temsrad_arm"]
hostile_models = {
    "elements_20000": dict(base, elements=20000),
    "elements_1e6": dict(base, elements=1e6),
    "L_1e200": dict(base, parameters=dict(base["parameters"], L=1e200)),
    "E_1e-300": dict(base, parameters=dict(base["parameters"], E=1e-300)),
    "modes_1e9": dict(base, modes=1e9),
}
for n, m in hostile_models.items():
    write("fuzz_model", n, m)

for n, r in requests.items():
    write("fuzz_request", n, r)
rr = requests["temsrad_rigid"]
path = rr["path"]
hostile_requests = {
    "duration_1e16": dict(rr, path=dict(path, duration=1e16)),
    "duration_1e308": dict(rr, path=dict(path, duration=1e308)),
    "duration_1e-300": dict(rr, path=dict(path, duration=1e-300)),
    "sample_rate_1e300": dict(rr, sample_rate=1e300),
    "sample_rate_1e-9": dict(rr, sample_rate=1e-9),
    "sample_rate_1e7": dict(rr, sample_rate=1e7),
    "pre_actuation_1e300": dict(rr, pre_actuation=1e300),
    "model_dev_zero": dict(rr, model="/dev/zero"),
    "samples_dev_zero": dict(rr, path={"type": "samples", "file": "/dev/zero"}),
    "samples_etc_shadow": dict(rr, path={"type": "samples", "file": "/etc/shadow"}),
    "samples_inline": dict(rr, path={"type": "samples", "file": "x.csv",
                                     "data": "t,theta_tip\n" + "".join(f"{k / 100},{0.001 * k}\n" for k in range(20))}),
    "elements_20000": dict(rr, model=hostile_models["elements_20000"]),
}
for n, r in hostile_requests.items():
    write("fuzz_request", n, r)

header = "t,tau,theta_hub,dtheta_hub,w_tip,theta_tip,eps_base,eps_mid,a_tip\n"
rows = "".join(f"{k / 1000},{0.01},{0.001 * k},0.1,0,0,0,0,0\n" for k in range(50))
write("fuzz_measurement", "clean", header + rows)
write("fuzz_measurement", "one_1e308", header + rows + "0.05,1e308,0,0,0,0,0,0,0\n")
write("fuzz_measurement", "nan", header + rows.replace("0.1,", "nan,", 1))
write("fuzz_measurement", "backwards_time", header + "0.1,0,0,0,0,0,0,0,0\n0.0,0,0,0,0,0,0,0,0\n")
write("fuzz_measurement", "shadow_like", "root:$6$abc:19000:0:99999:7:::\n")
print(f"fuzz_seeds: wrote {sum(1 for _ in out.rglob('*') if _.is_file())} seeds under {out}")
