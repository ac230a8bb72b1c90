"""Static instruction counts of the Pallas integration kernels for an H100 (sm_90), on any
machine, no GPU needed: each form of integrate_forms.BATCH_FORMS is lowered for CUDA through
Pallas Triton (``jax.export``), its Triton module compiled by the ``triton`` package for sm_90
and disassembled with the ``cuobjdump`` that package ships. The kernels are straight-line code
(no loop; the JSON says if one has a backward branch), so a thread runs each SASS instruction
once: instructions per voxel = SASS count x threads / voxels a program, and the time those
instructions need if issue alone bounded the kernel = warp instructions / (SMs x 4 schedulers
x clock). Compare that with the measured time (integrate_forms_gpu_*.json): near it, the
kernel is issue-bound and fewer instructions a voxel is what moves it; far below it, something
else (memory, the gather's L1 wavefronts, latency) is the bound. The XLA forms cannot be
compiled for a GPU here (XLA:GPU needs one); their counts come from the profiler on the device.
Needs ``pip install triton`` (3.6 tested; not a dependency of the project).
Run: python bench/sass_integrate.py [--batch 1024] [--forms pallas,pallas_rows_16]
"""

from __future__ import annotations

import collections
import os
import re
import subprocess
import sys
import tempfile

import jax
import jax.numpy as jnp

sys.path.insert(0, os.path.dirname(__file__))
from common import parser, write  # noqa: E402
from integrate_forms import BATCH_FORMS  # noqa: E402
from integrate_pallas import BLOCK, integrate_batch, to_storage  # noqa: E402

import lgas_jax as lg  # noqa: E402

TARGET = "__gpu$xla.gpu.triton"


def triton_module(form: dict, states, depths, views, cam) -> str:
    """The Triton module (text) that Pallas hands XLA for ``integrate_batch(**form)``."""
    from jax import export
    from jax._src.pallas.triton import pallas_call_registration as reg

    captured = []
    orig = reg.lowering.lower_jaxpr_to_triton_module

    def spy(*a, **k):
        r = orig(*a, **k)
        captured.append(r.module.operation.get_asm(enable_debug_info=False))
        return r

    reg.lowering.lower_jaxpr_to_triton_module = spy
    try:
        st = states.replace(labels=to_storage(states.labels, form.get("storage", "xyz")))
        export.export(jax.jit(lambda s, d, v: integrate_batch(s, d, v, cam, **form)),
                      platforms=["cuda"],
                      disabled_checks=[export.DisabledSafetyCheck.custom_call(TARGET)])(
            st, depths, views)
    finally:
        reg.lowering.lower_jaxpr_to_triton_module = orig
    return captured[-1]


def sass_of(ttir: str, num_warps: int, num_stages: int = 3) -> dict:
    """Compile a Triton module for sm_90 and count its SASS instructions by opcode."""
    try:
        import triton
        from triton.backends.compiler import GPUTarget
    except ImportError as e:
        raise SystemExit("bench/sass_integrate.py needs the triton package: pip install "
                         "triton") from e
    bin_dir = os.path.join(os.path.dirname(triton.__file__), "backends", "nvidia", "bin")
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "kernel.ttir")
        with open(src, "w") as f:
            f.write(ttir)
        k = triton.compile(src, target=GPUTarget("cuda", 90, 32),
                           options=dict(num_warps=num_warps, num_stages=num_stages))
        cubin = os.path.join(tmp, "kernel.cubin")
        with open(cubin, "wb") as f:
            f.write(k.asm["cubin"])
        cuobjdump = os.path.join(bin_dir, "cuobjdump")
        sass, usage = (subprocess.run([cuobjdump, flag, cubin], capture_output=True, text=True,
                                      check=True).stdout for flag in ("-sass", "-res-usage"))
    ins = re.findall(r"/\*([0-9a-f]{4,})\*/\s+(?:@!?U?P\w+\s+)?([A-Z0-9_.]+)([^;]*);", sass)
    ops = collections.Counter(op for _, op, _ in ins if op != "NOP")
    # a backward branch would make some instructions run more than once a thread
    backward = sum(1 for addr, op, arg in ins if op == "BRA"
                   and (m := re.search(r"0x([0-9a-f]+)", arg))
                   and int(m.group(1), 16) < int(addr, 16))
    res = dict(re.findall(r"(REG|SHARED|LOCAL):(\d+)", usage))
    return dict(instructions=sum(ops.values()), registers=int(res.get("REG", 0)),
                shared_bytes=int(res.get("SHARED", 0)), spill_bytes=int(res.get("LOCAL", 0)),
                backward_branches=backward, opcodes=dict(ops.most_common()))


def voxels_a_program(form: dict, shape) -> tuple[int, int]:
    """(lanes, voxels) of one program of ``form`` on a grid of ``shape`` (X, Y, Z): lanes
    counts the padded ones, which issue the same instructions."""
    nx, ny, nz = shape
    if form.get("rows"):
        n2 = nz if form.get("storage", "xyz") == "xyz" else nx
        p2 = 1 << (n2 - 1).bit_length()
        return form["rows"] * p2, form["rows"] * n2
    if form.get("run"):
        return form["block"] * form["run"], form["block"] * form["run"]
    if form.get("tile"):
        return form["tile"][0] * form["tile"][1], form["tile"][0] * form["tile"][1]
    b = form.get("block", BLOCK)
    return b, b


def main():
    p = parser("sass_integrate")
    p.set_defaults(out="bench/results/sass_integrate.json")
    p.add_argument("--batch", type=int, default=1024, help="scenes, for the issue-bound time")
    p.add_argument("--forms", default=None, help="comma-separated subset of BATCH_FORMS")
    p.add_argument("--sms", type=int, default=132, help="SMs (H100 SXM: 132)")
    p.add_argument("--clock-ghz", type=float, default=1.98,
                   help="SM clock (H100 SXM's maximum boost: 1.98)")
    args = p.parse_args()
    forms = BATCH_FORMS
    if args.forms:
        unknown = set(args.forms.split(",")) - set(BATCH_FORMS)
        if unknown:
            p.error(f"--forms: unknown {sorted(unknown)}; known: {sorted(BATCH_FORMS)}")
        forms = {k: v for k, v in BATCH_FORMS.items() if k in args.forms.split(",")}
    cam = lg.CameraConfig()
    scenes = lg.sample_scenes(jax.random.PRNGKey(0), lg.SceneConfig(), 2)
    states = jax.vmap(lg.init_grid)(scenes)
    views = jax.vmap(lg.initial_viewpoint)(scenes)
    depths = jnp.zeros((2, cam.height, cam.width), jnp.float32)
    shape = states.labels.shape[1:]
    n_vox = int(shape[0] * shape[1] * shape[2])
    issue_rate = args.sms * 4 * args.clock_ghz * 1e9  # warp instructions a second
    out = {}
    for name, form in forms.items():
        form = {k: v for k, v in form.items() if k != "interpret"}
        warps = form.get("num_warps", 4)
        s = sass_of(triton_module(form, states, depths, views, cam), warps)
        lanes, voxels = voxels_a_program(form, shape)
        threads = 32 * warps
        per_voxel = s["instructions"] * threads / voxels
        # programs of the whole batch x warps x instructions each
        programs = -(-n_vox // voxels)
        warp_instr = args.batch * programs * warps * s["instructions"]
        out[name] = dict(form=form, threads=threads, lanes=lanes, voxels=voxels,
                         instructions_per_voxel=per_voxel,
                         issue_bound_s=warp_instr / issue_rate, **s)
        print(f"{name:28s} {s['instructions']:5d} instr  {per_voxel:6.1f}/voxel  "
              f"issue-bound {1e3 * warp_instr / issue_rate:.3f} ms  regs {s['registers']}  "
              f"shared {s['shared_bytes']}", flush=True)
    write(args.out, dict(benchmark="sass_integrate", target="sm_90 (H100)", batch=args.batch,
                         grid=list(shape), sms=args.sms, clock_ghz=args.clock_ghz,
                         forms=out))


if __name__ == "__main__":
    main()
