"""High-level policy latency: time per action chunk (10 Euler steps, two cameras).

    .venv/bin/python bench/highlevel_latency.py                      # CPU: ViT-B/14 and tiny
    .venv/bin/python bench/highlevel_latency.py --device cuda --bf16 # the GPU figure

Each model is built with random weights (timing does not depend on them; nothing is
downloaded) at the paper's sizes: two 224x224 cameras through the backbone, 3 x 15 joint
angles, a 48 x 29 chunk, the U-Net at widths 256/512/1024, 10 denoising steps. The tiny
backbone is ViT-Ti/16 at 224 (5.5 M parameters) as a same-run baseline: the ratio says how
much of the time the DINOv2 ViT-B/14 costs. Goal: under 30 ms per chunk on an H100 in
bfloat16, inside the 200 ms a 5 Hz policy allows.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from humi.devices import pick_device
from humi.highlevel.flow_policy import FlowMatchingPolicy, PolicyConfig

BACKBONES = {"vit_b14_dinov2": ("vit_base_patch14_dinov2.lvd142m", {}),
             "vit_tiny": ("vit_tiny_patch16_224", {})}


def time_policy(name: str, kwargs: dict, device: torch.device, dtype: torch.dtype,
                repeats: int, steps: int) -> dict:
    model = FlowMatchingPolicy(PolicyConfig(backbone=name, backbone_kwargs=kwargs,
                                            random_init=True,  # timing only
                                            sampling_steps=steps)).to(device, dtype).eval()
    images = torch.rand(1, 2, 3, 224, 224, device=device, dtype=dtype)
    proprio = torch.randn(1, 3, 15, device=device, dtype=dtype)
    times = []
    for i in range(repeats + 3):
        if device.type == "cuda":
            torch.cuda.synchronize()
        start = time.perf_counter()
        with torch.inference_mode():
            model.sample(images, proprio)
        if device.type == "cuda":
            torch.cuda.synchronize()
        if i >= 3:
            times.append(1000 * (time.perf_counter() - start))
    encoder = model.encoder
    with torch.inference_mode():
        start = time.perf_counter()
        for _ in range(max(1, repeats // 2)):
            encoder(images, proprio)
        if device.type == "cuda":
            torch.cuda.synchronize()
        encode = 1000 * (time.perf_counter() - start) / max(1, repeats // 2)
    return {"mean_ms": float(np.mean(times)), "p50_ms": float(np.median(times)),
            "p95_ms": float(np.percentile(times, 95)), "encoder_ms": encode,
            "parameters_m": sum(p.numel() for p in model.parameters()) / 1e6}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--bf16", action="store_true")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    device = pick_device(args.device)
    dtype = torch.bfloat16 if args.bf16 else torch.float32
    results = {key: time_policy(name, kw, device, dtype, args.repeats, args.steps)
               for key, (name, kw) in BACKBONES.items()}
    if args.json:
        print(json.dumps({"device": str(device), "dtype": str(dtype), **results}, indent=2))
        return
    label = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    print(f"{label}, {dtype}, {args.steps} denoising steps, two 224x224 cameras:")
    for key, r in results.items():
        print(f"  {key:15s} {r['mean_ms']:8.1f} ms per chunk (p50 {r['p50_ms']:.1f}, p95 "
              f"{r['p95_ms']:.1f}; encoder {r['encoder_ms']:.1f} ms; "
              f"{r['parameters_m']:.0f} M parameters)")
    ratio = results["vit_b14_dinov2"]["mean_ms"] / results["vit_tiny"]["mean_ms"]
    print(f"  ViT-B/14 over the tiny baseline: {ratio:.2f}x")


if __name__ == "__main__":
    main()
