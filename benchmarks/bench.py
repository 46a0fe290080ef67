"""``make bench``: Sinkhorn, fmap chain, training step and preprocessing, naive vs optimized.

Every measurement (one op, one size ``V``, one fmap mode) runs in a fresh subprocess, so peak
memory is measured without the allocator state of earlier runs; modes alternate round by round so
that a change in machine load hits them alike. See ``benchmarks/README.md`` for how to read the
table. This is a benchmark, never a test: it asserts nothing.

Ops (``m = n = V``, features ``q = 256``, ``k = 128`` eigenpairs, sigma 0.1, 10 iterations):

- ``sinkhorn``: ``P = sinkhorn(x, y)``, ``P.backward(G)`` with a fixed ``G [V, V]`` allocated
  before the measurement (modes ``naive`` and ``dense``: the two that return ``P``), and the
  ``floor``: the three ``V x V x q`` matrix products that any exact method on dense features must
  do (the cost ``x y^T``, and ``Lbar y``, ``Lbar^T x`` for the feature gradients; nothing else), so
  ``naive / floor`` bounds the speed-up any such implementation can reach on this machine;
- ``chain``: Eq. 3 -> 4 -> 6 -> 7 (``WaveletFmap(mode)`` + ``rfm_unsup_loss``) forward + backward
  from fixed features (all modes);
- ``step``: one training step: DiffusionNet on both shapes (HKS in) + ``chain`` + Adam (all modes);
- ``preprocess``: ``preprocess_arrays`` throughput on a synthetic ~5K-vertex mesh, ``k = 128``;
- ``geo_mesh`` / ``geo_cloud``: the full ``V x V`` geodesic matrix (heat method) of a bumpy torus
  mesh / of ``V`` points sampled area-uniformly on it: ``naive`` = potpourri3d's solver one source
  at a time (the evaluation's path before the batched solver), ``batched`` = the batched solver;
- ``predict``: the shipped ``pretrained`` model's map of one pair of bumpy tori (features of both
  shapes computed before, as ``eval.py`` computes them once per shape): ``pretrained`` is what
  every test pair costs in ``eval.py`` besides its geodesic error; ``floor`` times only the two
  ``V x V`` products any such prediction does (the feature cost ``x y^T``, ``V x V x 256``, and
  the spectral nearest neighbours of the map, ``V x V x 128``);
- ``eval``: the geodesic error of one pair on a ``V``-vertex target whose rows are cached
  (``cached``: what every pair after a target's first costs) and with its rows computed first
  (``first``: a target's first pair, one batched solve of every ground-truth row).

Usage::

    python benchmarks/bench.py                       # V = 2K, 5K, 10K, 20K
    python benchmarks/bench.py --quick               # V = 2K, 5K, one round
    python benchmarks/bench.py --sizes 5000 --ops sinkhorn --rounds 5
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

# as train.py: huge pages for torch's large CPU buffers (the workers inherit it)
os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

MODES = ("naive", "dense", "lean", "online")
FLOOR = "floor"  # not an fmap mode: the products every exact Sinkhorn does (module docstring)
GEO_OPS = ("geo_mesh", "geo_cloud", "eval")
OPS = ("sinkhorn", "chain", "step", "predict", "preprocess", *GEO_OPS)
PREDICT_MODE = "pretrained"  # the predict op's mode: the shipped model
GEO_MODES = ("batched", "cached", "first")  # geodesic ops: naive (one source at a time) + these
OP_MODES = {
    "sinkhorn": ("naive", "dense", FLOOR),
    "chain": MODES,
    "step": MODES,
    "geo_mesh": ("naive", "batched"),
    "geo_cloud": ("naive", "batched"),
    "eval": ("cached", "first"),
    "predict": (PREDICT_MODE, FLOOR),
}
Q, K = 256, 128
# Peak extra bytes per entry of P (m * n) assumed before a smaller size has been measured.
DEFAULT_BYTES_PER_ENTRY = {"naive": 200.0, "dense": 16.0, "lean": 8.0, "online": 1.0, FLOOR: 4.0}
DEFAULT_BYTES_PER_ENTRY.update({"batched": 12.0, "cached": 8.0, "first": 12.0})
DEFAULT_BYTES_PER_ENTRY[PREDICT_MODE] = 16.0
PAGE = os.sysconf("SC_PAGE_SIZE")


# --------------------------------------------------------------------------------- meshes
def torus(n_verts: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A bumpy torus with about ``n_verts`` vertices (a ``nu x nv`` grid); ``seed`` deforms it."""
    nv = max(3, round(np.sqrt(n_verts / 2.0)))
    nu = max(3, n_verts // nv)
    u, v = np.meshgrid(
        np.arange(nu) * 2 * np.pi / nu, np.arange(nv) * 2 * np.pi / nv, indexing="ij"
    )
    a, b, c = np.random.default_rng(seed).uniform(0.05, 0.15, 3)
    big = 1.0 + a * np.sin(3 * u + 1.0) + b * np.cos(2 * v)
    small = 0.35 + c * np.sin(u + 2 * v)
    xyz = np.stack(
        [
            (big + small * np.cos(v)) * np.cos(u),
            (big + small * np.cos(v)) * np.sin(u),
            small * np.sin(v) * (1 + 0.2 * np.cos(u)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    p00, p10 = i * nv + j, ((i + 1) % nu) * nv + j
    p01, p11 = i * nv + (j + 1) % nv, ((i + 1) % nu) * nv + (j + 1) % nv
    faces = np.concatenate(
        [np.stack([p00, p10, p11], -1).reshape(-1, 3), np.stack([p00, p11, p01], -1).reshape(-1, 3)]
    )
    return xyz, faces.astype(np.int64)


def preprocess_pair(n_verts: int, path: Path) -> None:
    """Preprocess two deformed tori and save the fields a training step needs."""
    import torch

    from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays

    shapes = []
    for seed in (0, 1):
        shape = preprocess_arrays(*torus(n_verts, seed), PreprocessConfig(k=K), name=f"t{seed}")
        shapes.append(
            {
                "hks": torch.from_numpy(shape.descriptor("hks")),
                "mass": torch.from_numpy(shape.mass),
                "evals": torch.from_numpy(shape.evals),
                "evecs": torch.from_numpy(shape.evecs),
                "gradX": shape.gradX,
                "gradY": shape.gradY,
            }
        )
    torch.save(shapes, path)


# ------------------------------------------------------------------------- measurement
def rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * PAGE


class PeakSampler(threading.Thread):
    """Samples the resident set size every millisecond until stopped."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.peak = rss_bytes()
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.is_set():
            self.peak = max(self.peak, rss_bytes())
            time.sleep(0.001)

    def stop(self) -> int:
        self._stop_event.set()
        self.join()
        return max(self.peak, rss_bytes())


def measure(fn, device: str = "cpu") -> tuple[float, int, int]:
    """Wall time of ``fn()``, growth of resident memory above the level before it, peak RSS.

    The peak is the larger of a 1 ms sampler and the kernel's high-water mark (``ru_maxrss``)
    when the latter rose during the call. On a GPU: the time until the device has finished, and
    the peak of allocated device memory above the level before the call (third value: the
    device's peak allocation).
    """
    gc.collect()
    if device != "cpu":
        import torch

        torch.cuda.synchronize()
        base = torch.cuda.memory_allocated()
        torch.cuda.reset_peak_memory_stats()
        t0 = time.perf_counter()
        fn()
        torch.cuda.synchronize()
        elapsed = time.perf_counter() - t0
        peak = torch.cuda.max_memory_allocated()
        return elapsed, max(0, peak - base), peak
    base = rss_bytes()
    hw_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    sampler = PeakSampler()
    sampler.start()
    t0 = time.perf_counter()
    fn()
    elapsed = time.perf_counter() - t0
    peak = sampler.stop()
    hw_after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    if hw_after > hw_before:
        peak = max(peak, hw_after)
    return elapsed, max(0, peak - base), peak


# -------------------------------------------------------------------------------- worker
def _features(n: int, seed: int, torch, device: str = "cpu"):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, Q, generator=g).to(device).requires_grad_()


def _spectrum(n: int, seed: int, torch, device: str = "cpu"):
    from rfmnet.fmap.spectrum import Spectrum

    g = torch.Generator().manual_seed(seed)
    evecs = torch.linalg.qr(torch.randn(n, K, generator=g))[0] * (n**0.5)
    mass = torch.full((n,), 1.0 / n)
    evals = torch.sort(torch.rand(K, generator=g) * 200).values
    evals[0] = 0.0
    return Spectrum(evecs, evals, mass).to(device)


def torus_cloud(n_points: int, seed: int) -> np.ndarray:
    """``n_points`` points sampled area-uniformly on the bumpy torus (a 4x finer mesh of it)."""
    import trimesh

    v, f = torus(4 * n_points, seed)
    return np.asarray(trimesh.sample.sample_surface(trimesh.Trimesh(v, f), n_points, seed=seed)[0])


def make_geo_op(op: str, mode: str, n: int):
    """Zero-argument function for the geodesic ops (see the module docstring)."""
    import potpourri3d as pp3d

    from rfmnet.geometry.geodesics import GeodesicOracle, make_solver
    from rfmnet.metrics.geodesic_error import pair_geodesic_errors

    if op == "eval":
        v, f = torus(n, 0)
        rng = np.random.default_rng(0)
        p2p, gt = rng.integers(0, len(v), len(v)), np.arange(len(v))
        oracle = GeodesicOracle(v, f)
        if mode == "cached":
            oracle.rows(gt)

        def run():
            pair_geodesic_errors(p2p, gt, gt, oracle)

        return run
    if op == "geo_mesh":
        verts, faces = torus(n, 0)
    else:
        verts, faces = torus_cloud(n, 0), np.zeros((0, 3), np.int64)
    sources = np.arange(len(verts))
    if mode == "batched":
        return lambda: make_solver(verts, faces)(sources)

    def run():  # potpourri3d, one source at a time: the evaluation's former path
        solver = (
            pp3d.PointCloudHeatSolver(verts)
            if len(faces) == 0
            else pp3d.MeshHeatMethodDistanceSolver(verts, faces)
        )
        out = np.empty((len(verts), len(verts)), dtype=np.float32)
        for s in sources:
            out[s] = solver.compute_distance(int(s))

    return run


def make_op(op: str, mode: str, n: int, data: str | None, device: str = "cpu"):
    """Return a zero-argument function that runs one forward + backward of ``op``."""
    if op in GEO_OPS:
        return make_geo_op(op, mode, n)
    if op == "predict":
        return make_predict_op(mode, n)
    import torch

    from rfmnet.fmap.modules import WaveletFmap
    from rfmnet.fmap.sinkhorn import sinkhorn, sinkhorn_naive
    from rfmnet.losses.unsupervised import rfm_unsup_loss

    if op == "sinkhorn" and mode == FLOOR:
        x, y = _features(n, 0, torch, device).detach(), _features(n, 1, torch, device).detach()
        lbar = torch.empty(n, n, device=device)  # stands for the cost, then for its gradient

        def run():
            torch.mm(x, y.T, out=lbar)
            torch.mm(lbar, y)
            torch.mm(lbar.T, x)

        return run
    if op == "sinkhorn":
        x, y = _features(n, 0, torch, device), _features(n, 1, torch, device)
        grad = torch.randn(n, n, generator=torch.Generator().manual_seed(2)).to(device)
        fn = sinkhorn_naive if mode == "naive" else sinkhorn

        def run():
            fn(x, y).backward(grad)
            x.grad = y.grad = None

        return run
    fmap = WaveletFmap(mode=mode)
    if op == "chain":
        x, y = _features(n, 0, torch, device), _features(n, 1, torch, device)
        sp_x, sp_y = _spectrum(n, 3, torch, device), _spectrum(n, 4, torch, device)

        def run():
            out = fmap(x, y, sp_x, sp_y)
            rfm_unsup_loss(out.P, sp_x.evecs, sp_y.evecs, out.C).backward()
            x.grad = y.grad = None

        return run
    from rfmnet.backbones.diffusionnet import DiffusionNet
    from rfmnet.fmap.spectrum import Spectrum
    from rfmnet.geometry.sparse import to_torch_sparse

    sx, sy = torch.load(data, weights_only=False)
    for s in (sx, sy):
        s["gradX"], s["gradY"] = to_torch_sparse(s["gradX"]), to_torch_sparse(s["gradY"])
        for key, value in s.items():
            if isinstance(value, torch.Tensor):
                s[key] = value.to(device)
    sp_x, sp_y = Spectrum.from_shape_tensors(sx), Spectrum.from_shape_tensors(sy)
    torch.manual_seed(0)
    net = DiffusionNet(in_channels=16, out_channels=Q).to(device)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def run():
        opt.zero_grad(set_to_none=True)
        fx = net(sx["hks"], **{k: v for k, v in sx.items() if k != "hks"})
        fy = net(sy["hks"], **{k: v for k, v in sy.items() if k != "hks"})
        out = fmap(fx, fy, sp_x, sp_y)
        rfm_unsup_loss(out.P, sp_x.evecs, sp_y.evecs, out.C, p_evecs_y=out.P_evecs_y).backward()
        opt.step()

    return run


def make_predict_op(mode: str, n: int):
    """Zero-argument function for the ``predict`` op (see the module docstring)."""
    import torch

    if mode == FLOOR:
        x, y = _features(n, 0, torch).detach(), _features(n, 1, torch).detach()
        ex, ey = torch.randn(n, K), torch.randn(n, K)
        cost, near = torch.empty(n, n), torch.empty(n, n)

        def run():
            torch.mm(x, y.T, out=cost)
            torch.mm(ex, ey.T, out=near)

        return run
    from rfmnet.geometry.preprocess import preprocess_arrays
    from rfmnet.lit.predict import load_model, shape_inputs
    from rfmnet.matching import checkpoint_preprocessing
    from rfmnet.pretrained import resolve_checkpoint

    model = load_model(resolve_checkpoint("pretrained"))
    cfg = checkpoint_preprocessing(model)
    sx, sy = (preprocess_arrays(*torus(n, seed), cfg, name=f"t{seed}") for seed in (0, 1))
    batch = {"x": shape_inputs(model, sx), "y": shape_inputs(model, sy), "index": (0, 1)}

    def run():
        model.predict_map(batch)

    return run


def worker(spec: dict) -> dict:
    from rfmnet.runtime import torch_settings

    # as train.py does (flush_denormal=true), for every mode, unless --keep-denormals
    with torch_settings(spec["threads"], spec["flush"], spec.get("precision")):
        return _measure_spec(spec)


def _measure_spec(spec: dict) -> dict:
    device = spec.get("device", "cpu")
    if spec["op"] != "step":  # warm up the same code path on a tiny problem (lazy inits)
        make_op(spec["op"], spec["mode"], 300, None, device)()
    else:
        make_op("chain", spec["mode"], 300, None, device)()
    run = make_op(spec["op"], spec["mode"], spec["n"], spec.get("data"), device)
    if spec["op"] == "step":  # the first step allocates Adam's state: not what we measure
        run()
    elapsed, peak, rss = measure(run, device)
    return {"time": elapsed, "peak": peak, "rss": rss}


def run_worker(
    spec: dict, timeout: float, src: str | None = None, script: str | None = None
) -> dict:
    """One measurement in a fresh process; ``src``: import ``rfmnet`` from that ``src`` folder
    (another commit's checkout, :mod:`compare`) instead of the installed one; ``script``: run
    that ``bench.py``'s worker (the other commit's own, written for its API) instead of this
    one."""
    cmd = [sys.executable, script or os.path.abspath(__file__), "--worker", json.dumps(spec)]
    env = None if src is None else {**os.environ, "PYTHONPATH": src}
    try:
        res = subprocess.run(
            cmd, capture_output=True, text=True, timeout=timeout, check=False, env=env
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:.0f} s"}
    for line in res.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["no output"]
    return {"error": f"exit {res.returncode}: {tail[0][:120]}"}


# ------------------------------------------------------------------------------- driver
def mem_available() -> int:
    with open("/proc/meminfo") as fh:
        for line in fh:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return 0


def bench_preprocess(n_meshes: int) -> dict:
    from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays

    meshes = [torus(5000, seed) for seed in range(n_meshes)]
    preprocess_arrays(*torus(500, 99), PreprocessConfig(k=K))  # warm-up
    t0 = time.perf_counter()
    for v, f in meshes:
        preprocess_arrays(v, f, PreprocessConfig(k=K))
    elapsed = time.perf_counter() - t0
    return {"meshes": n_meshes, "verts": len(meshes[0][0]), "time": elapsed}


def fmt_row(cells, widths) -> str:
    pairs = enumerate(zip(cells, widths, strict=True))
    return "  ".join(str(c).rjust(w) if i else str(c).ljust(w) for i, (c, w) in pairs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", help="vertex counts V (default 2K 5K 10K 20K)")
    ap.add_argument("--quick", action="store_true", help="V = 2K, 5K; one round; 1 mesh")
    ap.add_argument("--ops", nargs="+", choices=OPS, default=list(OPS))
    ap.add_argument(
        "--modes",
        nargs="+",
        choices=(*MODES, FLOOR, *GEO_MODES, PREDICT_MODE),
        default=[*MODES, FLOOR, *GEO_MODES, PREDICT_MODE],
        help=f"fmap modes, and {FLOOR!r} (sinkhorn: the products every exact method does)",
    )
    ap.add_argument("--rounds", type=int, help="repetitions (default 3 up to 5K, then 1)")
    ap.add_argument("--threads", type=int, default=os.cpu_count(), help="torch threads")
    ap.add_argument("--mem-limit-gb", type=float, default=20.0, help="skip configs above this")
    ap.add_argument("--max-seconds", type=float, default=900.0, help="skip configs above this")
    ap.add_argument("--meshes", type=int, help="meshes for the preprocessing throughput (3)")
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument(
        "--keep-denormals",
        action="store_true",
        help="do not flush float32 denormals to zero (train.py's flush_denormal=false), all modes",
    )
    ap.add_argument("--device", default="cpu", help="cpu or cuda (peak = device memory there)")
    ap.add_argument(
        "--matmul-precision",
        choices=("highest", "high", "medium"),
        default="highest",
        help="float32 matmul precision (high: TF32 on GPUs); the Sinkhorn kernels stay exact",
    )
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        print("RESULT " + json.dumps(worker(json.loads(args.worker))), flush=True)
        return 0

    sizes = args.sizes or ([2000, 5000] if args.quick else [2000, 5000, 10000, 20000])
    import torch

    if args.device == "cpu":
        where, free = f"{os.cpu_count()} cores", mem_available()
    elif args.device.startswith("cuda") and torch.cuda.is_available():
        where, free = torch.cuda.get_device_name(args.device), torch.cuda.mem_get_info()[0]
    else:
        ap.error(f"--device {args.device}: no such device here (cpu or cuda)")
    limit = min(args.mem_limit_gb * 2**30, 0.85 * free)
    print(
        f"# rfmnet bench on {args.device} ({where}), matmul {args.matmul_precision}: "
        f"torch {torch.__version__}, {args.threads} threads, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, "
        f"memory limit {limit / 2**30:.1f} GB, "
        f"THP_MEM_ALLOC_ENABLE={os.environ.get('THP_MEM_ALLOC_ENABLE')}, "
        f"denormals {'kept' if args.keep_denormals else 'flushed'}",
        flush=True,
    )
    results: list[dict] = []
    tmp = tempfile.TemporaryDirectory(prefix="rfmnet-bench-")
    per_entry: dict[tuple[str, str], float] = {}
    per_time: dict[tuple[str, str], tuple[int, float]] = {}
    for op in [o for o in args.ops if o != "preprocess"]:
        for n in sizes:
            data = None
            if op == "step":
                data = str(Path(tmp.name) / f"pair{n}.pt")
                t0 = time.perf_counter()
                preprocess_pair(n, Path(data))
                took = time.perf_counter() - t0
                print(f"# preprocessed the V={n} pair in {took:.1f} s", flush=True)
            modes = [m for m in args.modes if m in OP_MODES[op]]
            rounds = args.rounds or (1 if args.quick or n > 5000 else 3)
            runs: dict[str, list[dict]] = {m: [] for m in modes}
            skip: dict[str, str] = {}
            for mode in modes:
                est_mem = per_entry.get((op, mode), DEFAULT_BYTES_PER_ENTRY[mode]) * n * n
                if est_mem > limit:
                    gb, lim = est_mem / 2**30, limit / 2**30
                    skip[mode] = f"skipped: needs ~{gb:.0f} GB > {lim:.0f} GB"
                elif (op, mode) in per_time:
                    n0, t0 = per_time[(op, mode)]
                    est_t = t0 * (n / n0) ** 2
                    if est_t > args.max_seconds:
                        skip[mode] = f"skipped: needs ~{est_t:.0f} s > {args.max_seconds:.0f} s"
            for _ in range(rounds):
                for mode in modes:
                    if mode in skip:
                        continue
                    spec = {
                        "op": op,
                        "mode": mode,
                        "n": n,
                        "threads": args.threads,
                        "data": data,
                        "flush": not args.keep_denormals,
                        "device": args.device,
                        "precision": args.matmul_precision,
                    }
                    res = run_worker(spec, timeout=args.max_seconds * 2 + 120)
                    if "error" in res:
                        skip[mode] = res["error"]
                        continue
                    runs[mode].append(res)
            for mode in modes:
                row = {"op": op, "n": n, "mode": mode}
                if runs[mode] and mode not in skip:
                    row["time"] = statistics.median(r["time"] for r in runs[mode])
                    row["peak"] = statistics.median(r["peak"] for r in runs[mode])
                    row["rss"] = max(r["rss"] for r in runs[mode])
                    row["rounds"] = len(runs[mode])
                    if mode != "naive" and runs.get("naive") and "naive" not in skip:
                        # round r ran naive and this mode one after the other: their ratio is
                        # what a single run would have reported, so the spread shows the noise
                        pairs = zip(runs["naive"], runs[mode], strict=False)
                        row["round_ratios"] = [a["time"] / b["time"] for a, b in pairs]
                    per_entry[(op, mode)] = 1.2 * max(row["peak"] / (n * n), 1.0)
                    per_time[(op, mode)] = (n, row["time"])
                else:
                    row["note"] = skip.get(mode, "no result")
                results.append(row)
                print(f"# {op} V={n} {mode}: {row.get('time', row.get('note'))}", flush=True)
    prep = None
    if "preprocess" in args.ops:
        prep = bench_preprocess(args.meshes or (1 if args.quick else 3))
    print_table(results, prep)
    if args.json:
        args.json.write_text(json.dumps({"results": results, "preprocess": prep}, indent=2))
    print(f"# load average at the end: {os.getloadavg()[0]:.1f}")
    return 0


def print_table(results: list[dict], prep: dict | None) -> None:
    head = ["op", "V", "mode", "time [s]", "x naive", "peak [MB]", "peak/(mn*4)", "mem / naive"]
    head.append("RSS [GB]")
    widths = [9, 6, 7, 9, 8, 10, 11, 11, 8]
    print()
    print(fmt_row(head, widths))
    print(fmt_row(["-" * w for w in widths], widths))
    naive = {(r["op"], r["n"]): r for r in results if r["mode"] == "naive" and "time" in r}
    for r in results:
        mn4 = r["n"] * r["n"] * 4
        if "time" not in r:
            cells = [r["op"], r["n"], r["mode"], "-", "-", "-", "-", "-", "-"]
            print(fmt_row(cells, widths), r["note"])
            continue
        ref = naive.get((r["op"], r["n"]))
        speed = f"{ref['time'] / r['time']:.1f}x" if ref else "n/a"
        mem = f"{r['peak'] / ref['peak']:.3f}" if ref and ref["peak"] else "n/a"
        print(
            fmt_row(
                [
                    r["op"],
                    r["n"],
                    r["mode"],
                    f"{r['time']:.2f}",
                    speed,
                    f"{r['peak'] / 2**20:.0f}",
                    f"{r['peak'] / mn4:.2f}",
                    mem,
                    f"{r['rss'] / 2**30:.2f}",
                ],
                widths,
            )
        )
    spread = [r for r in results if len(r.get("round_ratios", [])) > 1]
    if spread:
        print("\nx naive round by round (naive and the mode measured one after the other):")
        for r in spread:
            ratios = ", ".join(f"{v:.1f}x" for v in r["round_ratios"])
            print(f"  {r['op']} V={r['n']} {r['mode']}: {ratios}")
    if any(r["op"] == "sinkhorn" and r["mode"] == FLOOR and "time" in r for r in results):
        print(
            f"\n{FLOOR}: the three V x V x {Q} matrix products of the Sinkhorn op alone (the cost "
            "and the two feature gradients); its 'x naive' is the most any exact implementation "
            "can gain here"
        )
    floors = {r["n"]: r for r in results if r["op"] == "predict" and r["mode"] == FLOOR}
    for r in results:
        if r["op"] == "predict" and r["mode"] == PREDICT_MODE and "time" in r:
            ref = floors.get(r["n"], {})
            ratio = f"{r['time'] / ref['time']:.1f}x its floor" if "time" in ref else "no floor"
            print(f"\npredict V={r['n']}: {r['time']:.3f} s a pair with the shipped model, {ratio}")
    if prep:
        rate = prep["meshes"] / prep["time"]
        print(
            f"\npreprocess: {prep['meshes']} meshes of {prep['verts']} vertices (k={K}) in "
            f"{prep['time']:.1f} s = {rate:.3f} meshes/s (one process)"
        )


if __name__ == "__main__":
    sys.exit(main())
