"""What the GPU will execute, measured without a GPU: ``python -m warp_pf.kernel_stats``.

Compiles the step kernels of one (L, stencils, precision) to sm_90 (H100/H200) machine
code with the NVRTC that ships inside warp-lang — no driver or GPU needed — and reads,
per kernel, the registers, spills (local memory) and stack from ``cuobjdump
-res-usage`` and the SASS instructions of its loops from ``cuobjdump -sass``.  The
site loop is the longest loop that reads or writes global memory (φ, h) with no such
loop inside it; its length is the static number of instructions a thread issues per
evolving site (the loop body runs once per site).  ``--h-sum float fixed`` compares the
two h accumulations (``numerics.h_sum``).

Needs the two disassemblers from PyPI: ``pip install nvidia-cuda-cuobjdump
nvidia-cuda-nvdisasm`` (the ``test`` extra has them).  ``tests/test_kernel_budget.py``
uses this to fail when a change makes the update kernels grow.
"""

from __future__ import annotations

if __name__ == "__main__":  # --version answered before the imports below (seconds: SciPy, matplotlib, Warp)
    from ._version import exit_early_on_version

    exit_early_on_version("python -m warp_pf.kernel_stats")

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from ._version import add_version
from .describe import with_generated
from .kernels import step_kernels
from .params import ADVECTIONS, H_SUMS, LAPLACIANS
from .warp_runtime import init_warp


def tool(name: str) -> str | None:
    """Path of a CUDA binary utility: on PATH, or inside the ``nvidia-cuda-*`` wheels."""
    found = shutil.which(name)
    if found:
        return found
    for base in sys.path:
        for cand in glob.glob(os.path.join(base, "nvidia", "**", "bin", name), recursive=True):
            return cand
    return None


@dataclass
class KernelStats:
    """Static resources of one compiled kernel."""

    name: str
    registers: int
    local_bytes: int
    stack_bytes: int
    shared_bytes: int
    instructions: int
    site_loop: int
    site_local: int = 0  # LDL/STL in the site loop: spills to the ABI stack, which ``local_bytes`` does not count

    def blocks_per_sm(self, block_dim: int) -> int:
        """Resident blocks per SM that the register file allows (65536 registers, 2048 threads)."""
        return min(65536 // (max(self.registers, 1) * block_dim), 2048 // block_dim, 32)


def compile_cubin(L: int, laplacian: str, advection: str, precision: str, arch: int = 90, h_sum: str = "float") -> str:
    """Compile the step module to an sm_``arch`` cubin; returns its path."""
    import warp as wp

    init_warp()
    kern = step_kernels(L, LAPLACIANS[laplacian], ADVECTIONS[advection], precision, h_sum)
    m = wp.get_module(kern["module"])
    m._compile(output_arch=arch, use_ptx=False)
    # the cache directory of exactly this source (name + content hash): other checkouts compile
    # modules of the same name, and "…_float32_*" would also match the "…_float32_hfixed" module
    ident = m.get_module_identifier(block_dim=m.resolve_options(wp.config)["block_dim"])
    cubins = glob.glob(os.path.join(wp.config.kernel_cache_dir, ident, f"*.sm{arch}.cubin"))
    if len(cubins) != 1:
        raise RuntimeError(f"expected one sm_{arch} cubin for {kern['module']} in {ident}, found {cubins}")
    return cubins[0]


def _resources(cubin: str, cuobjdump: str) -> dict[str, dict[str, int]]:
    out = subprocess.run([cuobjdump, "-res-usage", cubin], capture_output=True, text=True, check=True).stdout
    res, name = {}, None
    for line in out.splitlines():
        m = re.match(r"\s*Function (\S+):", line)
        if m:
            name = m.group(1)
        elif name and "REG:" in line:
            res[name] = {k: int(v) for k, v in re.findall(r"(\w+):(\d+)", line) if not k.startswith("CONSTANT")}
            name = None
    return res


def _sass(cubin: str, fn: str, cuobjdump: str) -> list[tuple[int, str]]:
    nvdisasm = tool("nvdisasm")
    env = dict(os.environ)
    if nvdisasm:
        env["PATH"] = os.path.dirname(nvdisasm) + os.pathsep + env.get("PATH", "")
    out = subprocess.run(
        [cuobjdump, "-sass", "-fun", fn, cubin], capture_output=True, text=True, env=env, check=True
    ).stdout
    return [(int(m.group(1), 16), m.group(2)) for m in re.finditer(r"/\*([0-9a-f]{4,})\*/\s+(.*?);", out)]


# global loads and stores: a site loop reads φ or h and writes φ or h; a tile reduction works in
# shared memory, and the spin loop that generic float64 atomics carry (for a shared address) uses
# generic LD/ST/ATOM
_GLOBAL = re.compile(r"^(?:@!?U?P\w+\s+)?(?:LDG|STG|REDG)\b")


def _site_loop(ins: list[tuple[int, str]]) -> tuple[int, int]:
    """Instructions of the longest loop over sites (one that loads or stores global memory, none
    inside it), and how many of them are local-memory loads and stores (LDL/STL).

    A loop is a backward branch and its target.  Not counted: the block reductions
    (``tile_sum`` of the per-cell sums, longer than the site loop in some kernels) and the
    outer grid-stride loop over blocks, which encloses the site loops.  A site loop that
    holds an atomic's spin loop (float64 ``atomic_add``) counts it in.
    """
    loops = []
    for addr, text in ins:
        m = re.search(r"\bBRA\s+(?:\S+,\s*)?`?\(?\.?L?_?x?_?(0x[0-9a-f]+)", text)
        if m and re.sub(r"^@!?U?P\w+\s+", "", text).startswith("BRA") and int(m.group(1), 16) < addr:
            loops.append((int(m.group(1), 16), addr))
    sites = [(t, a) for t, a in loops if any(_GLOBAL.match(text) for x, text in ins if t <= x <= a)]
    inner = [(t, a) for t, a in sites if not any(t <= t2 and a2 <= a and (t2, a2) != (t, a) for t2, a2 in sites)]
    if not inner:
        return 0, 0
    t, a = max(inner, key=lambda ta: sum(1 for x, _ in ins if ta[0] <= x <= ta[1]))
    body = [re.sub(r"^@!?U?P\w+\s+", "", text) for x, text in ins if t <= x <= a]
    return len(body), sum(1 for text in body if re.match(r"(LDL|STL)\b", text))


def kernel_stats(
    L: int = 41, laplacian: str = "9pt", advection: str = "upwind3", precision: str = "float32", h_sum: str = "float"
):
    """Per-kernel :class:`KernelStats` of one step module (forward kernels only)."""
    cuobjdump = tool("cuobjdump")
    if cuobjdump is None:
        raise FileNotFoundError("cuobjdump not found: pip install nvidia-cuda-cuobjdump nvidia-cuda-nvdisasm")
    cubin = compile_cubin(L, laplacian, advection, precision, h_sum=h_sum)
    out = {}
    for fn, r in _resources(cubin, cuobjdump).items():
        m = re.match(r"([a-z_]+?)_[0-9a-f]+_cuda_kernel_forward$", fn)
        if not m:
            continue
        ins = _sass(cubin, fn, cuobjdump)
        out[m.group(1)] = KernelStats(
            m.group(1),
            r.get("REG", 0),
            r.get("LOCAL", 0),
            r.get("STACK", 0),
            r.get("SHARED", 0),
            len(ins),
            *_site_loop(ins),
        )
    return out


#: the kernels, precisions and h sums docs/performance.md tabulates (tests/test_kernel_budget.py guards the same)
DOC_KERNELS = ("update_cells", "predict_cells", "correct_cells")
DOC_VARIANTS = (("float32", "float"), ("float64", "float"), ("float32", "fixed"), ("float64", "fixed"))
#: the page and the block between its ``<!-- generated by`` and ``<!-- end of generated -->`` markers
DOC_PAGE = "docs/performance.md"


def markdown(stats: dict[tuple[str, str], dict[str, KernelStats]], block_dim: int = 256) -> str:
    """The machine-code table of docs/performance.md from ``stats[(precision, h_sum)]`` (:func:`kernel_stats`
    of the 9-point Laplacian and upwind advection at L = 41): registers, spills, blocks per SM at
    ``block_dim`` and the site loop of each update kernel."""
    out = [
        f"| kernel | precision | h_sum | registers | spills [B] | blocks/SM at {block_dim} "
        "| site loop (SASS instructions) |",
        "|---|---|---|---|---|---|---|",
    ]
    for prec, hs in DOC_VARIANTS:
        for name in DOC_KERNELS:
            k = stats[prec, hs][name]
            out.append(
                f"| {name} | {prec} | {hs} | {k.registers} | {k.local_bytes} | {k.blocks_per_sm(block_dim)} | "
                f"{k.site_loop} |"
            )
    return "\n".join(out) + "\n"


def write_docs(root: str = ".") -> str:
    """Compile the four variants, write their table into docs/performance.md's generated block; its path."""
    stats = {key: kernel_stats(41, "9pt", "upwind3", *key) for key in DOC_VARIANTS}
    path = Path(root) / DOC_PAGE
    path.write_text(with_generated(path.read_text(), markdown(stats)))
    return str(path)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m warp_pf.kernel_stats", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_version(p)
    p.add_argument("--L", type=int, default=41)
    p.add_argument("--laplacian", default="9pt", choices=list(LAPLACIANS))
    p.add_argument("--advection", default="upwind3", choices=list(ADVECTIONS))
    p.add_argument("--precision", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    p.add_argument("--block-dim", type=int, default=256)
    p.add_argument("--h-sum", nargs="+", default=["float"], choices=list(H_SUMS), help="numerics.h_sum variants")
    p.add_argument(
        "--write-docs",
        action="store_true",
        help=f"write the table of every variant into {DOC_PAGE} (run from the repository's root) and exit",
    )
    a = p.parse_args(argv)
    if a.write_docs:
        print(write_docs())
        return 0
    print(
        f"{'kernel':<15} {'prec':<8} {'h_sum':<6} {'regs':>4} {'spill B':>7} {'stack B':>7} {'smem B':>6} "
        f"{'blocks/SM':>9} {'SASS':>5} {'site loop':>9} {'loop LDL/STL':>12}"
    )
    for prec in a.precision:
        for hs in a.h_sum:
            for s in kernel_stats(a.L, a.laplacian, a.advection, prec, hs).values():
                print(
                    f"{s.name:<15} {prec:<8} {hs:<6} {s.registers:>4} {s.local_bytes:>7} {s.stack_bytes:>7} "
                    f"{s.shared_bytes:>6} {s.blocks_per_sm(a.block_dim):>9} {s.instructions:>5} {s.site_loop:>9} "
                    f"{s.site_local:>12}"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
