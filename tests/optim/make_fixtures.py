#!/usr/bin/env python3
"""Writes the checked-in PyTorch-parity fixtures of tests/optim (needs Debian's python3-torch):

  /usr/bin/python3 tests/optim/make_fixtures.py

tests/data/optim/optimizers.safetensors
    Every optimizer configuration of CONFIGS runs STEPS steps of torch.optim (single-tensor
    code path, foreach=False) on two parameters in two groups (group 1 with its own lr and
    weight decay), in float64 and float32, with deterministic gradients
        g = scale * (p - target) + 0.1 * p * p * p
    (the C++ test evaluates the same expression in the same order). Parameter p1 gets no
    gradient (grad None) on the steps in SKIP_P1, so its per-parameter step count lags.
      init.p0, init.p1, target.*, scale.*         the problem (float64)
      <dtype>.<config>.p0 / .p1                   [STEPS, ...] parameter values after each step
      <dtype>.<config>.state.<i>.<key>            torch's final optimizer state, named as fec names it
tests/data/optim/clip.safetensors
    torch.nn.utils.clip_grad_norm_ on two fixed gradients (float64):
      clip.grad.g0 / g1; clip.<case>.g0 / g1 (clipped), clip.<case>.total (returned norm)
tests/data/optim/schedulers.safetensors
    Learning rates of a two-group SGD (base lrs 0.1 and 0.02) under torch schedulers,
    [steps + 1, 2] (t = 0 after construction, then after each scheduler.step()):
      sched.step        StepLR(step_size=3, gamma=0.5), 12 steps
      sched.cosine      CosineAnnealingLR(T_max=10, eta_min=1e-3), 10 steps
      sched.warmup_cos  LambdaLR with transformers' get_cosine_schedule_with_warmup lambda
                        (warmup 3, total 12), 12 steps
      sched.lambda      LambdaLR(lambda t: 0.9 ** t), 8 steps
"""
import math
import pathlib
import sys

import torch

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "fixtures"))
import fixture_io  # noqa: E402

OUT = HERE.parent / "data" / "optim"
STEPS = 10
SKIP_P1 = {3, 7}  # 1-based steps on which p1.grad is None

# name: (kind, options, group-1 overrides). Mirrored by kConfigs in optimizer_parity_test.cpp.
CONFIGS = {
    "sgd_plain": ("sgd", dict(lr=0.1), dict(lr=0.05)),
    "sgd_momentum": ("sgd", dict(lr=0.1, momentum=0.9), dict(lr=0.05)),
    "sgd_dampening": ("sgd", dict(lr=0.1, momentum=0.9, dampening=0.3), dict(lr=0.05)),
    "sgd_nesterov": ("sgd", dict(lr=0.1, momentum=0.9, nesterov=True), dict(lr=0.05)),
    "sgd_weight_decay": ("sgd", dict(lr=0.1, momentum=0.5, weight_decay=0.05), dict(lr=0.05, weight_decay=0.2)),
    "sgd_maximize": ("sgd", dict(lr=0.05, momentum=0.9, maximize=True), dict(lr=0.02)),
    "adam": ("adam", dict(lr=0.05), dict(lr=0.02)),
    "adam_amsgrad": ("adam", dict(lr=0.05, betas=(0.8, 0.99), amsgrad=True), dict(lr=0.02)),
    "adam_l2": ("adam", dict(lr=0.05, weight_decay=0.1), dict(lr=0.02, weight_decay=0.3)),
    "adamw": ("adamw", dict(lr=0.05, weight_decay=0.1), dict(lr=0.02, weight_decay=0.3)),
    "adamw_amsgrad": ("adamw", dict(lr=0.05, betas=(0.85, 0.95), eps=1e-6, weight_decay=0.1, amsgrad=True,
                                    maximize=True), dict(lr=0.02)),
}

INIT = {
    "p0": [[0.5, -1.2], [2.0, 0.3], [-0.7, 1.1]],
    "p1": [1.5, -0.4, 0.05, -2.2],
}
TARGET = {
    "p0": [[0.1, 0.4], [-0.3, 0.8], [0.0, -0.5]],
    "p1": [-0.6, 0.9, 0.2, 0.0],
}
SCALE = {
    "p0": [[1.0, 2.0], [0.5, 3.0], [1.5, 0.25]],
    "p1": [0.8, 1.2, 4.0, 0.6],
}


def make_optimizer(kind, options, group1, params):
    groups = [{"params": [params[0]]}, dict(group1, params=[params[1]])]
    if kind == "sgd":
        return torch.optim.SGD(groups, foreach=False, **options)
    if kind == "adam":
        return torch.optim.Adam(groups, foreach=False, **options)
    return torch.optim.AdamW(groups, foreach=False, **options)


def grad_of(p, name):
    s = torch.tensor(SCALE[name], dtype=p.dtype)
    t = torch.tensor(TARGET[name], dtype=p.dtype)
    return s * (p - t) + 0.1 * p * p * p


def run_optimizers(out):
    for name in INIT:
        out["init." + name] = torch.tensor(INIT[name], dtype=torch.float64)
        out["target." + name] = torch.tensor(TARGET[name], dtype=torch.float64)
        out["scale." + name] = torch.tensor(SCALE[name], dtype=torch.float64)
    for dtype, tag in ((torch.float64, "f64"), (torch.float32, "f32")):
        for cname, (kind, options, group1) in CONFIGS.items():
            params = [torch.tensor(INIT[n], dtype=dtype, requires_grad=True) for n in ("p0", "p1")]
            opt = make_optimizer(kind, options, group1, params)
            traj = {"p0": [], "p1": []}
            for step in range(1, STEPS + 1):
                with torch.no_grad():
                    params[0].grad = grad_of(params[0], "p0")
                    params[1].grad = None if step in SKIP_P1 else grad_of(params[1], "p1")
                opt.step()
                traj["p0"].append(params[0].detach().clone())
                traj["p1"].append(params[1].detach().clone())
            for n in traj:
                out[f"{tag}.{cname}.{n}"] = torch.stack(traj[n])
            for i, st in opt.state_dict()["state"].items():
                for key, value in st.items():
                    if value is None:
                        continue
                    out[f"{tag}.{cname}.state.{i}.{key}"] = torch.as_tensor(value).to(dtype)


def run_clip(out):
    g0 = torch.tensor([[0.3, -1.7], [2.5, 0.1], [-0.9, 0.4]], dtype=torch.float64)
    g1 = torch.tensor([1.1, -0.2, 0.05, -3.0], dtype=torch.float64)
    out["clip.grad.g0"], out["clip.grad.g1"] = g0, g1
    cases = {"l2": (1.0, 2.0), "inf": (0.5, math.inf), "l1": (2.0, 1.0), "l3": (1.5, 3.0), "noclip": (100.0, 2.0)}
    for case, (max_norm, norm_type) in cases.items():
        params = [g0.clone().requires_grad_(), g1.clone().requires_grad_()]
        for p, g in zip(params, (g0, g1)):
            p.grad = g.clone()
        total = torch.nn.utils.clip_grad_norm_(params, max_norm, norm_type)
        out[f"clip.{case}.g0"], out[f"clip.{case}.g1"] = params[0].grad, params[1].grad
        out[f"clip.{case}.total"] = total.reshape(())


def hf_cosine_with_warmup(warmup, total):
    def f(step):
        if step < warmup:
            return float(step) / float(max(1, warmup))
        progress = float(step - warmup) / float(max(1, total - warmup))
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * 0.5 * 2.0 * progress)))
    return f


def run_schedulers(out):
    S = torch.optim.lr_scheduler
    cases = {
        "step": (lambda o: S.StepLR(o, step_size=3, gamma=0.5), 12),
        "cosine": (lambda o: S.CosineAnnealingLR(o, T_max=10, eta_min=1e-3), 10),
        "warmup_cos": (lambda o: S.LambdaLR(o, hf_cosine_with_warmup(3, 12)), 12),
        "lambda": (lambda o: S.LambdaLR(o, lambda t: 0.9 ** t), 8),
    }
    for name, (make, steps) in cases.items():
        params = [torch.zeros(1, requires_grad=True), torch.zeros(1, requires_grad=True)]
        opt = torch.optim.SGD([{"params": [params[0]], "lr": 0.1}, {"params": [params[1]], "lr": 0.02}], lr=0.1)
        sched = make(opt)
        rows = [[g["lr"] for g in opt.param_groups]]
        for _ in range(steps):
            opt.step()
            sched.step()
            rows.append([g["lr"] for g in opt.param_groups])
        out["sched." + name] = torch.tensor(rows, dtype=torch.float64)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    meta = {"generator": "tests/optim/make_fixtures.py", "torch": torch.__version__}
    for fname, fn in (("optimizers", run_optimizers), ("clip", run_clip), ("schedulers", run_schedulers)):
        out = {}
        fn(out)
        fixture_io.save(OUT / f"{fname}.safetensors", out, meta)
        print(f"wrote {OUT / fname}.safetensors: {len(out)} tensors")


if __name__ == "__main__":
    main()
