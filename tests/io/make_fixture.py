#!/usr/bin/env python3
"""Writes the checked-in fixtures of tests/io (run from anywhere; needs Debian's python3-torch):

  /usr/bin/python3 tests/io/make_fixture.py

tests/data/io/pytorch_style.safetensors
    A small state-dict-like file laid out exactly as safetensors' save_file writes it
    (python3-safetensors is not packaged in Debian, so the layout rules of the reference
    writer, safetensors/src/tensor.rs `prepare`, are applied here by hand): compact JSON with
    "__metadata__" first, entries sorted by dtype alignment (reference Dtype order, largest
    first) then name, contiguous offsets, header padded with spaces to 8 bytes. Tensor bytes
    come from PyTorch itself (including its F16 / BF16 rounding).
tests/data/io/pytorch_style.json
    For each tensor: dtype, shape and the values PyTorch reads back (`.double().tolist()`,
    bools as 0/1), so the C++ test compares against PyTorch's own decoding.
tests/data/io/torch_float_only.safetensors
    The state dict of a small torch module laid out like tests/io/checkpoint_test_model.hpp's
    Net (fc1: Linear(6, 24), bn: BatchNorm1d(24), drop: Dropout, fc2: Linear(24, 3)), its
    batch-norm statistics updated by three training batches, saved with its floating-point
    tensors only, so without bn.num_batches_tracked (what torch's strict load_state_dict
    accepts, filling the counter in as 0).
tests/data/io/torch_float_only_golden.safetensors
    An input, the module's eval-mode output for it, and num_batches_tracked as torch's strict
    load_state_dict of the float-only dict leaves it in a fresh module whose counter was 5.
tests/data/io/half_golden.json
    PyTorch's float32 -> F16 / BF16 rounding and F16 / BF16 -> float32 decoding:
    hand-picked edge cases listed bit by bit, plus FNV-1a-64 digests over (a) all 65536
    bit patterns decoded and (b) one million float32 bit patterns from splitmix64 (seed 0)
    encoded. NaN results are hashed as one canonical value (PyTorch drops the sign of a
    BF16 NaN; fec keeps it; a NaN's sign and payload carry no meaning here).
"""
import json
import math
import pathlib
import struct

import numpy as np
import torch

OUT = pathlib.Path(__file__).resolve().parent.parent / "data" / "io"

# Reference Dtype order (increasing alignment) and the torch dtype for each name.
DTYPES = ["BOOL", "U8", "I8", "I16", "U16", "F16", "BF16", "I32", "U32", "F32", "F64", "I64", "U64"]
TORCH = {torch.bool: "BOOL", torch.uint8: "U8", torch.int8: "I8", torch.int16: "I16",
         torch.float16: "F16", torch.bfloat16: "BF16", torch.int32: "I32", torch.float32: "F32",
         torch.float64: "F64", torch.int64: "I64"}


def tensor_bytes(t):
    t = t.contiguous()
    if t.dtype in (torch.float16, torch.bfloat16):
        t = t.view(torch.int16)
    return t.numpy().tobytes()  # little-endian on this host


def save_like_safetensors(tensors, metadata, path):
    items = sorted(tensors.items(), key=lambda kv: (-DTYPES.index(TORCH[kv[1].dtype]), kv[0]))
    header = {}
    if metadata is not None:
        header["__metadata__"] = metadata
    offset, blobs = 0, []
    for name, t in items:
        b = tensor_bytes(t)
        header[name] = {"dtype": TORCH[t.dtype], "shape": list(t.shape),
                        "data_offsets": [offset, offset + len(b)]}
        offset += len(b)
        blobs.append(b)
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    path.write_bytes(struct.pack("<Q", len(text)) + text + b"".join(blobs))


def fnv1a64(data: bytes) -> int:
    h = 0xCBF29CE484222325
    for byte in data:
        h ^= byte
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def splitmix64_u32(n, seed=0):
    with np.errstate(over="ignore"):
        x = (np.uint64(seed) + np.arange(1, n + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15))
        z = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z & np.uint64(0xFFFFFFFF)).astype(np.uint32)


def f32_from_bits(bits):
    return torch.from_numpy(np.asarray(bits, dtype=np.uint32).view(np.float32).copy())


def half_bits(t16):
    return t16.view(torch.int16).numpy().view(np.uint16)


def canonical16(bits, exp_mask, mant_mask):
    bits = bits.copy()
    nan = ((bits & exp_mask) == exp_mask) & ((bits & mant_mask) != 0)
    bits[nan] = 0x7FFF
    return bits


def canonical32(bits):
    bits = bits.copy()
    nan = ((bits & 0x7F800000) == 0x7F800000) & ((bits & 0x007FFFFF) != 0)
    bits[nan] = 0x7FFFFFFF
    return bits


def golden():
    # float32 inputs, by bit pattern, chosen to hit every rounding branch of both formats.
    edge = [0x00000000, 0x80000000, 0x3F800000, 0xBF800000, 0x7F800000, 0xFF800000, 0x7FC00000,
            0x477FE000,  # 65504, largest F16
            0x477FEFFF,  # just below the F16 overflow tie
            0x477FF000,  # 65520: tie between 65504 and 65536 -> inf
            0x33800000,  # 2^-24, smallest F16 subnormal
            0x33000000,  # 2^-25: tie between 0 and 2^-24 -> 0
            0x33000001,  # just above -> 2^-24
            0x33C00000,  # 1.5 * 2^-24: tie -> 2 * 2^-24
            0x387FC000,  # largest F16 subnormal
            0x387FE000,  # tie between largest subnormal and smallest normal
            0x38800000,  # 2^-14, smallest F16 normal
            0x3F808000,  # 1 + 2^-8: BF16 tie -> even (1.0)
            0x3F818000,  # 1 + 3 * 2^-8: BF16 tie -> even (up)
            0x3F808001,  # just above a BF16 tie
            0x3F801000,  # 1 + 2^-11: F16 tie -> even (1.0)
            0x3F803000,  # 1 + 3 * 2^-11: F16 tie -> up
            0x40490FDB,  # pi
            0x3EAAAAAB,  # 1/3
            0x7F7FFFFF,  # FLT_MAX: BF16 rounds to inf
            0x7F7F7FFF,  # just below the BF16 overflow tie
            0x00800000,  # FLT_MIN: F16 -> 0, BF16 exact
            0x00000001,  # smallest float subnormal
            0x007FFFFF,  # largest float subnormal
            0xC2F6E979,  # -123.456
            0x3DCCCCCD]  # 0.1
    x = f32_from_bits(edge)
    out = {"edge": [{"f32": b, "f16": int(h), "bf16": int(g)}
                    for b, h, g in zip(edge, half_bits(x.half()), half_bits(x.bfloat16()))]}

    every = torch.from_numpy(np.arange(65536, dtype=np.uint32).astype(np.uint16).view(np.int16).copy())
    f16_dec = every.view(torch.float16).float().numpy().view(np.uint32)
    bf16_dec = every.view(torch.bfloat16).float().numpy().view(np.uint32)
    out["decode_all_f16_fnv1a64"] = fnv1a64(canonical32(f16_dec).astype("<u4").tobytes())
    out["decode_all_bf16_fnv1a64"] = fnv1a64(canonical32(bf16_dec).astype("<u4").tobytes())

    n = 1_000_000
    r = f32_from_bits(splitmix64_u32(n))
    out["encode_count"] = n
    out["encode_f16_fnv1a64"] = fnv1a64(canonical16(half_bits(r.half()), 0x7C00, 0x03FF).astype("<u2").tobytes())
    out["encode_bf16_fnv1a64"] = fnv1a64(canonical16(half_bits(r.bfloat16()), 0x7F80, 0x007F).astype("<u2").tobytes())
    return out


class FloatOnlyNet(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.fc1 = torch.nn.Linear(6, 24)
        self.bn = torch.nn.BatchNorm1d(24)
        self.drop = torch.nn.Dropout(0.2)
        self.fc2 = torch.nn.Linear(24, 3)

    def forward(self, x):
        return self.fc2(self.drop(torch.relu(self.bn(self.fc1(x)))))


def float_only_state_dict():
    torch.manual_seed(0)
    net = FloatOnlyNet()
    with torch.no_grad():
        for _ in range(3):
            net(torch.randn(8, 6))
    net.eval()
    sd = {k: v for k, v in net.state_dict().items() if v.is_floating_point()}
    assert "bn.num_batches_tracked" not in sd and int(net.bn.num_batches_tracked) == 3
    fresh = FloatOnlyNet()
    with torch.no_grad():
        fresh.bn.num_batches_tracked.fill_(5)
    result = fresh.load_state_dict(dict(sd), strict=True)  # a plain dict: no version metadata
    assert not result.missing_keys and not result.unexpected_keys
    fresh.eval()
    x = torch.randn(4, 6)
    with torch.no_grad():
        y = fresh(x)
    save_like_safetensors(sd, None, OUT / "torch_float_only.safetensors")
    save_like_safetensors({"input": x, "output": y,
                           "num_batches_tracked_after_load": fresh.bn.num_batches_tracked.clone()},
                          None, OUT / "torch_float_only_golden.safetensors")


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    tensors = {
        "conv.weight": torch.arange(24, dtype=torch.float32).reshape(2, 3, 2, 2) * 0.25 - 3.0,
        "conv.bias": torch.tensor([0.5, -1.25], dtype=torch.float32),
        "bn.running_mean": torch.tensor([0.1, 0.2, 0.3], dtype=torch.float32),
        "bn.num_batches_tracked": torch.tensor(7, dtype=torch.int64),
        "half": torch.tensor([1.0, -2.5, 65504.0, 6e-8, 0.1]).half(),
        "bf": torch.tensor([[1.0, math.pi], [-0.1, 1e30]]).bfloat16(),
        "double": torch.tensor([1.0 / 3.0, -2e-300, 1e300], dtype=torch.float64),
        "i32": torch.tensor([-7, 2**31 - 1], dtype=torch.int32),
        "u8": torch.tensor([0, 128, 255], dtype=torch.uint8),
        "mask": torch.tensor([True, False, False, True]),
        "empty": torch.zeros(0, 3),
    }
    save_like_safetensors(tensors, {"format": "pt"}, OUT / "pytorch_style.safetensors")
    expect = {name: {"dtype": TORCH[t.dtype], "shape": list(t.shape),
                     "values": [float(v) for v in t.double().flatten().tolist()]}
              for name, t in tensors.items()}
    (OUT / "pytorch_style.json").write_text(json.dumps(expect, indent=1) + "\n")
    (OUT / "half_golden.json").write_text(json.dumps(golden(), indent=1) + "\n")
    float_only_state_dict()


if __name__ == "__main__":
    main()
