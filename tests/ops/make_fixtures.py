#!/usr/bin/env python3
"""Writes tests/data/ops/torch_golden.json, PyTorch's values and gradients for rows of the op
table (tests/ops/op_table.hpp). Run with Debian's python3-torch, from anywhere:

  /usr/bin/python3 tests/ops/make_fixtures.py

For each row: the inputs (drawn here, in float64, from the row's domains), the output of the
PyTorch function that row mirrors, a random output gradient, and the gradient of every input.
tests/ops/torch_parity_test.cpp runs the C++ row of the same name on these inputs and compares
(the C++ test never needs torch). The row names and input shapes must match op_table.hpp; the
C++ test fails on a name it does not know or on differing shapes.
"""
import json
import pathlib

import torch
import torch.nn.functional as F

torch.set_default_dtype(torch.float64)
GEN = torch.Generator().manual_seed(20240601)


def real(shape):
    return torch.randn(shape, generator=GEN)


def positive(shape):
    return 0.5 + 1.5 * torch.rand(shape, generator=GEN)


def unit(shape):
    return 0.05 + 0.9 * torch.rand(shape, generator=GEN)


def away(*kinks):
    def draw(shape):
        x = 4.0 * torch.rand(shape, generator=GEN) - 2.0
        for k in kinks:  # push values within 0.1 of a kink out to 0.1..0.2 away
            near = (x - k).abs() < 0.1
            x = torch.where(near, k + torch.sign(x - k + 1e-12) * (0.1 + (x - k).abs()), x)
        return x
    return draw


def distinct(shape):
    n = 1
    for s in shape:
        n *= s
    perm = torch.randperm(n, generator=GEN).double()
    jitter = 0.04 * torch.rand(n, generator=GEN) - 0.02
    return (0.1 * (perm - n // 2) + jitter).reshape(shape)


def grid(shape):
    """Integers -1, 0, 1: exact ties between inputs."""
    return torch.randint(-1, 2, shape, generator=GEN).double()


def chunk_uneven(x):
    p = x.chunk(3, 1)
    return torch.cat([p[0] ** 2, p[1] * 2.0, p[2].exp()], 1)


def chunk_fewer_pieces(x):
    p = x.chunk(4)
    assert len(p) == 3
    return torch.cat([p[2], p[0] * 3.0, p[1] ** 2], 0)


def split_sizes_last_dim(x):
    p = x.split([1, 3, 2], -1)
    return torch.cat([p[2], p[0] ** 2, p[1] * -1.5], 1)


def split_size_2_dim0(x):
    p = x.split(2)
    return torch.cat([p[1] * 2.0, p[2], p[0] ** 2], 0)


R, P, U, D, NZ, G = real, positive, unit, distinct, away(0.0), grid

# name: ([(shape, domain), ...], function of the input tensors). Inputs torch does not
# differentiate (bce's pos_weight) are listed in NO_GRAD and get a null gradient.
ROWS = {
    "add_same": ([((2, 3), R), ((2, 3), R)], lambda a, b: a + b),
    "add_bcast_2x3_3": ([((2, 3), R), ((3,), R)], lambda a, b: a + b),
    "add_bcast_scalar": ([((2, 3), R), ((), R)], lambda a, b: a + b),
    "add_bcast_4x1x3_2x1": ([((4, 1, 3), R), ((2, 1), R)], lambda a, b: a + b),
    "sub_bcast_2x3_2x1": ([((2, 3), R), ((2, 1), R)], lambda a, b: a - b),
    "sub_bcast_scalar_lhs": ([((), R), ((2, 3), R)], lambda a, b: a - b),
    "mul_bcast_4x1x3_2x1": ([((4, 1, 3), R), ((2, 1), R)], lambda a, b: a * b),
    "div_bcast_2x3_3": ([((2, 3), R), ((3,), P)], lambda a, b: a / b),
    "div_bcast_4x1x3_2x1": ([((4, 1, 3), R), ((2, 1), P)], lambda a, b: a / b),
    "neg": ([((2, 3), R)], lambda a: -a),
    "pow_scalar_2_5": ([((2, 3), P)], lambda a: a ** 2.5),
    "pow_tensor_bcast": ([((2, 3), P), ((3,), R)], lambda a, b: torch.pow(a, b)),
    "scalar_forms": ([((2, 3), P)], lambda x: ((2.0 - x) * 3.0 + 1.5) / 2.0 + 1.0 / x - (x - 0.5)),
    "exp": ([((3, 4), R)], torch.exp),
    "log": ([((3, 4), P)], torch.log),
    "sqrt": ([((3, 4), P)], torch.sqrt),
    "abs": ([((3, 4), NZ)], torch.abs),
    "clamp": ([((4, 5), away(-0.5, 0.7))], lambda x: torch.clamp(x, -0.5, 0.7)),
    "tanh": ([((3, 4), R)], torch.tanh),
    "sigmoid": ([((3, 4), R)], torch.sigmoid),
    "relu": ([((3, 4), NZ)], torch.relu),
    "leaky_relu": ([((3, 4), NZ)], lambda x: F.leaky_relu(x, 0.2)),
    "leaky_relu_default": ([((3, 4), NZ)], F.leaky_relu),
    "softplus": ([((3, 4), R)], F.softplus),
    "silu": ([((3, 4), R)], F.silu),
    "mish": ([((3, 4), R)], F.mish),
    "gelu_exact": ([((3, 4), R)], F.gelu),
    "gelu_tanh": ([((3, 4), R)], lambda x: F.gelu(x, approximate="tanh")),
    "softmax_dim0_3d": ([((2, 3, 4), R)], lambda x: torch.softmax(x, 0)),
    "softmax_neg2": ([((2, 3, 4), R)], lambda x: torch.softmax(x, -2)),
    "log_softmax_dim1_3d": ([((2, 3, 4), R)], lambda x: torch.log_softmax(x, 1)),
    "sum_dims_0_2_keepdim": ([((2, 3, 4), R)], lambda x: x.sum((0, 2), keepdim=True)),
    "mean_neg1_neg3": ([((2, 3, 4), R)], lambda x: x.mean((-1, -3))),
    "var_all": ([((3, 4), R)], lambda x: torch.var(x)),
    "var_dim1": ([((2, 3, 4), R)], lambda x: torch.var(x, 1)),
    "var_dims_0_neg1_pop_keepdim": ([((2, 3, 4), R)],
                                    lambda x: torch.var(x, (0, -1), unbiased=False, keepdim=True)),
    "max_dim0_keepdim": ([((3, 4, 2), D)], lambda x: torch.max(x, 0, keepdim=True)[0]),
    "max_all": ([((3, 4), D)], torch.max),
    "matmul_bcast_batch": ([((2, 1, 3, 4), R), ((3, 4, 2), R)], torch.matmul),
    "matmul_batched_x_2d": ([((2, 3, 4), R), ((4, 5), R)], torch.matmul),
    "matmul_2d_x_batched": ([((3, 4), R), ((2, 4, 5), R)], torch.matmul),
    "matmul_1d_1d": ([((4,), R), ((4,), R)], torch.matmul),
    "matmul_1d_3d": ([((4,), R), ((2, 4, 3), R)], torch.matmul),
    "matmul_3d_1d": ([((2, 3, 4), R), ((4,), R)], torch.matmul),
    "linear_bias": ([((5, 3), R), ((4, 3), R), ((4,), R)], F.linear),
    "linear_3d_input": ([((2, 5, 3), R), ((4, 3), R), ((4,), R)], F.linear),
    "linear_1d_input": ([((3,), R), ((4, 3), R), ((4,), R)], F.linear),
    "reshape_infer": ([((2, 3, 4), R)], lambda x: x.reshape(6, -1) ** 2),
    "permute_201": ([((2, 3, 4), R)], lambda x: x.permute(2, 0, 1) ** 2),
    "permute_negative_dims": ([((2, 3, 4), R)], lambda x: x.permute(-1, 0, 1)),
    "concat_3_pieces": ([((2, 1, 3), R), ((2, 2, 3), R), ((2, 3, 3), R)],
                        lambda a, b, c: torch.cat([a, b, c], 1) ** 2),
    "slice_step2": ([((3, 7, 2), R)], lambda x: x[:, 1:6:2] ** 2),
    "slice_negative_bounds": ([((3, 7), R)], lambda x: x[..., -5:-1:2]),
    "slice_clipped_end": ([((5, 2), R)], lambda x: x[2:100]),
    "select_negative": ([((3, 4), R)], lambda x: x.select(1, -2)),
    "index_select_repeats": ([((4, 3), R)], lambda x: torch.index_select(x, 0, torch.tensor([2, 0, 2, 2])) ** 2),
    "index_select_last_dim": ([((2, 3, 4), R)], lambda x: torch.index_select(x, -1, torch.tensor([1, 1, 0, 3]))),
    "stack_dim1": ([((2, 3), R), ((2, 3), R)], lambda a, b: torch.stack([a, b], 1)),
    "mse_mean": ([((4, 3), R), ((4, 3), R)], F.mse_loss),
    "smooth_l1_beta_0_5_sum": ([((4, 3), R), ((4, 3), R)],
                               lambda a, b: F.smooth_l1_loss(a, b, reduction="sum", beta=0.5)),
    "smooth_l1_beta_2_none": ([((4, 3), R), ((4, 3), R)],
                              lambda a, b: F.smooth_l1_loss(a, b, reduction="none", beta=2.0)),
    "bce_logits_mean": ([((4, 3), R), ((4, 3), U)], F.binary_cross_entropy_with_logits),
    "bce_logits_pos_weight": ([((4, 3), R), ((4, 3), U), ((3,), P)],
                              lambda x, y, w: F.binary_cross_entropy_with_logits(x, y, pos_weight=w)),
    "gaussian_nll_mean": ([((4, 3), R), ((4, 3), R), ((4, 3), P)], F.gaussian_nll_loss),
    "gaussian_nll_full_sum": ([((4, 3), R), ((4, 3), R), ((4, 3), P)],
                              lambda x, y, v: F.gaussian_nll_loss(x, y, v, full=True, reduction="sum")),
    "gaussian_nll_row_var_4x1": ([((4, 3), R), ((4, 3), R), ((4, 1), P)],
                                 lambda x, y, v: F.gaussian_nll_loss(x, y, v, full=True)),
    "gaussian_nll_row_var_4": ([((4, 3), R), ((4, 3), R), ((4,), P)],
                               lambda x, y, v: F.gaussian_nll_loss(x, y, v, reduction="none")),
    # Issue 9 (appended, so the rows above keep their inputs).
    "elu": ([((3, 4), NZ)], F.elu),
    "elu_alpha_0_5": ([((3, 4), NZ)], lambda x: F.elu(x, 0.5)),
    "sin": ([((3, 4), R)], torch.sin),
    "cos": ([((3, 4), R)], torch.cos),
    "maximum_same": ([((3, 4), D), ((3, 4), D)], torch.maximum),
    "maximum_bcast_2x3_3": ([((2, 3), D), ((3,), D)], torch.maximum),
    "maximum_ties": ([((4, 3), G), ((4, 3), G)], torch.maximum),
    "maximum_ties_bcast": ([((4, 3), G), ((3,), G)], torch.maximum),
    "minimum_bcast_4x1x3_2x1": ([((4, 1, 3), D), ((2, 1), D)], torch.minimum),
    "minimum_ties": ([((4, 3), G), ((4, 3), G)], torch.minimum),
    "where_same": ([((3, 4), NZ), ((3, 4), R), ((3, 4), R)], lambda c, a, b: torch.where(c > 0, a, b)),
    "where_bcast": ([((2, 1, 3), NZ), ((4, 3), R), ((2, 1, 1), R)], lambda c, a, b: torch.where(c > 0, a, b)),
    "logsumexp_last": ([((3, 5), R)], lambda x: torch.logsumexp(x, -1)),
    "logsumexp_dim0_keepdim": ([((3, 4, 2), R)], lambda x: torch.logsumexp(x, 0, keepdim=True)),
    "logsumexp_middle": ([((2, 3, 4), R)], lambda x: torch.logsumexp(x, 1)),
    "logsumexp_large": ([((2, 6), R)], lambda x: torch.logsumexp(x * 10.0 + 800.0, 1)),
    "chunk_uneven": ([((2, 7, 2), R)], chunk_uneven),
    "chunk_fewer_pieces": ([((5, 2), R)], chunk_fewer_pieces),
    "split_sizes_last_dim": ([((2, 6), R)], split_sizes_last_dim),
    "split_size_2_dim0": ([((5, 3), R)], split_size_2_dim0),
    "repeat_more_dims": ([((2, 3), R)], lambda x: x.repeat(2, 1, 2) ** 2),
    "repeat_same_rank": ([((3, 1, 2), R)], lambda x: x.repeat(1, 4, 1) * x),
    "stack_init_list_repeated": ([((2, 3), R), ((2, 3), R)], lambda a, b: torch.stack([a, b, a], -1) ** 2),
}

NO_GRAD = {("bce_logits_pos_weight", 2), ("where_same", 0), ("where_bcast", 0)}


def entry(t):
    return {"shape": list(t.shape), "values": t.detach().reshape(-1).tolist()}


def main():
    cases = {}
    for name, (args, fn) in ROWS.items():
        xs = [domain(shape).requires_grad_((name, i) not in NO_GRAD) for i, (shape, domain) in enumerate(args)]
        y = fn(*xs)
        gy = torch.randn(y.shape, generator=GEN)
        wrt = [x for x in xs if x.requires_grad]
        grads = iter(torch.autograd.grad(y, wrt, gy))
        cases[name] = {"inputs": [entry(x) for x in xs], "output": entry(y), "grad_output": entry(gy),
                       "grads": [entry(next(grads)) if x.requires_grad else None for x in xs]}
    out = pathlib.Path(__file__).resolve().parents[1] / "data" / "ops" / "torch_golden.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    head = {"generated_by": "tests/ops/make_fixtures.py", "torch_version": torch.__version__,
            "dtype": "float64"}
    lines = [f" {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    body = [f"  {json.dumps(k)}: {json.dumps(v, separators=(',', ':'))}" for k, v in cases.items()]
    out.write_text("{\n" + "\n".join(lines) + '\n "cases": {\n' + ",\n".join(body) + "\n }\n}\n")
    print(f"wrote {len(cases)} cases to {out}")


if __name__ == "__main__":
    main()
