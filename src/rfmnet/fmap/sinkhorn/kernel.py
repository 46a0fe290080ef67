"""The stabilized Sinkhorn kernel: exact unrolled gradients without storing the iterates.

Same algorithm as :func:`rfmnet.fmap.sinkhorn.sinkhorn_naive` (SPEC "Sinkhorn as in the authors'
code"), same values and gradients, but autograd never sees an ``[m, n]`` matrix.

Potentials. A log-domain row or column normalization only adds a vector to the log kernel, so
every iterate is ``L0 + f 1^T + 1 g^T`` with ``L0 = log K [m, n]`` and potentials ``f [m]``,
``g [n]``::

    f_t = -LSE_j(L0 + g_{t-1}),  g_t = -LSE_i(L0 + f_t),   t = 1..T,  g_0 = 0
    f_* = -LSE_j(L0 + g_T),      P   = exp(L0 + f_* + g_T)

The forward pass keeps only these ``2T + 1`` vectors. The backward pass is reverse mode through
this vector recursion: the Jacobian of an LSE is the normalized matrix of that stage, so each
normalization costs one matrix-vector product, and the gradient w.r.t. ``L0`` is a sum of stage
matrices times rank-one factors, contracted with the features in one blocked pass at the end.
This is the exact gradient of the unrolled iteration (no implicit differentiation, no
convergence assumption), equal to plain autograd through ``sinkhorn_naive``; it lives in
:mod:`rfmnet.fmap.sinkhorn.sweep`.

Weighted marginals (``log_a [m]``, ``log_b [n]``, mean-1 weights in the log): the iteration
starts from ``g_0 = log_b`` (the kernel of the weighted measure, ``K diag(b)``), and the
normalizations become ``f_t = log_a - LSE_j(L0 + g_{t-1})`` and
``g_t = log_b - LSE_i(L0 + f_t)`` (the final ``f_*`` has no ``log_a``: rows of ``P`` sum to 1).
The marginals are constants, so the Jacobian of each normalization is still its row- (or
column-) *normalized* stage matrix; the kernel keeps those stages' potentials,
``fh_t = f_t - log_a`` and ``gh_t = g_t - log_b``, beside the iterates: stage
``A_t = exp(L0 + fh_t + g_{t-1})``, ``B_t = exp(L0 + f_t + gh_t)``. Without marginals the two
lists hold the same tensors and nothing changes.

Stabilized kernel. Stage matrices differ only by diagonal scalings,
``exp(L0 + f + g) = diag(a) Kr diag(b)`` with ``Kr = exp(L0 + f_r + g_r)`` for a reference stage
``(f_r, g_r)``, ``a = exp(f - f_r)``, ``b = exp(g - g_r)``. With ``Kr`` stored (its entries are
<= 1: the reference stage is normalized) a normalization is a plain matrix-vector product, with no
exponential. This is exact in floating point as long as the scalings stay in range: every stage
must satisfy ``max log a + max log b <= 55`` (and each ``<= 55``; ``RANGE_LIMIT``, for float32,
whose normal range ends at ``e^-87``; 12x that for float64). Then every entry that is significant
(``> e^-30``) in some stage is a normal float in ``Kr``, and nothing overflows. The check is
made on every stage. The fast path stores ``exp(L0 - rowmax)``; when a stage leaves its range
(columns far from every row, e.g. the parts of a full shape missing from a partial one), the
kernel is rebuilt as the first column-normalized iterate ``B_1`` (computed in the log domain, so
no column is lost), and if that fails too it works in the log domain (one exponential per stage
and entry; still lean, only slower). When ``P`` itself is requested the buffer is rescaled in
place to the final stage, so the dense path returns the buffer without a copy.

Storage (``storage=``) and the fmap modes built on it (``mode=`` of
:func:`rfmnet.fmap.sinkhorn.sinkhorn`):

- ``"lean"``: one ``[m, n]`` buffer per pair. Forward: one GEMM for the cost and one exponential
  pass, then ``2T`` matrix-vector products; backward: ``2T`` matrix-vector products and one
  blocked contraction pass (two GEMMs against the features). fmap mode ``dense`` (the default:
  :func:`~rfmnet.fmap.sinkhorn.sinkhorn_lean`, ``P`` returned as the buffer itself) and mode
  ``lean`` (``P`` only as a :class:`~rfmnet.fmap.sinkhorn.SoftMap`).
- ``"online"``: nothing ``[m, n]`` is ever allocated (two reusable blocks of ``block_elems``
  entries); the cost is recomputed from the features in row blocks for every pass (one GEMM per
  pass, about ``4T + 4`` passes plus two per product with ``P``), so it is several times slower.
  Memory ``O((m + n) q + block)``, for pairs beyond what a dense buffer allows. fmap mode
  ``online``.

Devices. On CPU the stabilized kernel above is the fast path. On any other device (a GPU) the
range checks would read potentials on the host, and each read stalls the stream; there the kernels
run in the log domain from the start (buffer ``L0 - alpha``, one exponential per stage and entry,
which a GPU does at memory speed), with no host read anywhere in forward or backward. Values and
gradients are the same; the ``dense`` mode then returns ``P`` in a new tensor beside the buffer.

Cost normalization. ``mean(d)`` has a closed form from the features
(``mean|x - xbar|^2 + mean|y - ybar|^2 + |xbar - ybar|^2``), differentiated by plain autograd; so
``log K = -scale * d`` with ``scale = 1 / (2 sigma^2 mean(d))`` and the custom nodes only see
``(x, y, scale)``. The clamp ``d >= 0`` is applied to the values; its derivative (zero where
rounding made ``d`` negative, i.e. where ``x_i = y_j`` numerically) is not reproduced, which
changes the gradient by rounding-level amounts only.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

import torch

from rfmnet.fmap.sinkhorn.defaults import RANGE_LIMIT, TILE_ELEMS
from rfmnet.fmap.sinkhorn.numerics import exp_, lse_rows_, spans, vexp, vlog
from rfmnet.fmap.sinkhorn.sweep import reverse_sweep
from rfmnet.runtime import denormals_flushed_to_zero, exact_matmul


def _sync_free(device: torch.device) -> bool:
    """Whether the kernels on ``device`` must not read device values on the host.

    On a GPU every such read (``float(t)``, ``bool(t)``) stalls the CUDA stream; there the
    kernels run in the log domain throughout, which needs no range checks (module docstring).
    """
    return device.type != "cpu"


def _plus(v: torch.Tensor, log_w: torch.Tensor | None) -> torch.Tensor:
    """``v + log_w``, or ``v`` itself (the same tensor) for a uniform marginal."""
    return v if log_w is None else v + log_w


class _OutOfRange(Exception):
    """Raised internally when a stage's scalings leave the stabilized kernel's exact range."""


def _limit(dtype: torch.dtype) -> float:
    """The exact range of the stabilized kernel, in log units, for a floating dtype."""
    return RANGE_LIMIT * (12.0 if dtype == torch.float64 else 1.0)


def _fits(f: torch.Tensor, g: torch.Tensor, ref: tuple[torch.Tensor, torch.Tensor]) -> bool:
    """Whether stage ``(f, g)`` is exact as ``diag(a) Kr diag(b)`` for reference ``ref``."""
    lim = _limit(f.dtype)
    da = float((f - ref[0]).max()) if f.numel() else 0.0
    db = float((g - ref[1]).max()) if g.numel() else 0.0
    return da <= lim and db <= lim and da + db <= lim  # False for NaN


def kernel_mode(fn):
    """Run ``fn`` with full-precision float32 matrix products (no TF32 / bf16: see
    :mod:`rfmnet.runtime`) and, on CPU, denormal floats flushed to zero (x86 FTZ/DAZ); restore
    both after.

    The stabilized kernel ``exp(L0 - rowmax)`` of trained features has many entries below
    float32's normal range (``e^-87``); arithmetic on such denormals is 10-100x slower on x86
    CPUs, which made a 5K training step take 5 s instead of 1.5 s. Flushing them changes values
    by less than ``1e-38``: every entry that matters (``> e^-30``, see the module docstring) is a
    normal float.
    """

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        first = next(a for a in args if isinstance(a, torch.Tensor))
        cpu = not _sync_free(first.device)  # GPU work: the CPU's float mode does not matter
        with exact_matmul(), denormals_flushed_to_zero(cpu):
            return fn(*args, **kwargs)

    return wrapped


class StabilizedKernel:
    """The log kernel ``L0 = -scale * clamp(|x_i - y_j|^2, 0)`` of one pair and its stages.

    Internally ``L0`` is shifted by its row maxima ``alpha`` (and the row potentials by
    ``+alpha``): ``P`` does not change when a row of ``L0`` is shifted (the first row
    normalization absorbs it), so the gradient w.r.t. the shift is exactly zero, and the
    potentials stay of order ``log n`` instead of ``scale * d ~ 50``. In float32 that keeps the
    reconstructed stage matrices normalized to rounding level, which the exact backward needs.

    Args:
        xc: ``[m, q]`` centred features of M (detached).
        yc: ``[n, q]`` centred features of N (detached).
        scale: ``1 / (2 sigma^2 mean(d))``, a 0-dim tensor (no host read on a GPU).
        buf: ``[m, n]`` storage (``storage="lean"``) or ``None`` (``"online"``).
        block_elems: entries per temporary block (at least a third of the matrix with a buffer).
        log_a: ``[m]`` log row marginal (mean-1 weights), ``None`` for uniform.
        log_b: ``[n]`` log column marginal, ``None`` for uniform.
    """

    def __init__(
        self,
        xc: torch.Tensor,
        yc: torch.Tensor,
        scale: torch.Tensor,
        buf,
        block_elems: int,
        log_a: torch.Tensor | None = None,
        log_b: torch.Tensor | None = None,
    ) -> None:
        self.m, self.n = xc.shape[0], yc.shape[0]
        self.log_a, self.log_b = log_a, log_b
        self.device = xc.device
        self.sync_free = _sync_free(xc.device)
        self.xc, self.yc, self.scale = xc, yc, scale
        xsq = xc.square().sum(-1, keepdim=True)  # [m, 1]
        ysq = yc.square().sum(-1, keepdim=True)  # [n, 1]
        # L0 = xa @ ya^T = 2 s x.y - s |x|^2 - s |y|^2 in one GEMM.
        self.xa = torch.cat([xc, xsq, torch.ones_like(xsq)], dim=1)  # [m, q + 2]
        self.ya = torch.cat([(2.0 * scale) * yc, -scale * torch.ones_like(ysq), -scale * ysq], 1)
        self.xsq, self.ysq = xsq.squeeze(1), ysq.squeeze(1)
        self.rows = max(1, block_elems // max(self.n, 1))
        self.cols = max(1, block_elems // max(self.m, 1))
        # rows per cache-sized tile (smaller blocks, as in the tests, give smaller tiles)
        self.tile = max(1, min(TILE_ELEMS, block_elems) // max(self.n, 1))
        if self.device.type != "cpu":  # no cache to fit in: one launch per block
            self.tile = self.rows
        if buf is not None:  # few, big blocks (each op has a fixed cost): scratch <= m n / 3
            self.rows = max(self.rows, -(-self.m // 3))
            self.cols = max(self.cols, -(-self.n // 3))
        self.buf = buf
        self.mode = "log"  # "exp": buf holds exp(L0 + f_r + g_r); "log": buf (if any) holds L0
        self.ref: tuple[torch.Tensor, torch.Tensor] | None = None  # (f_r, g_r) of the exp mode
        self.contract_ref: tuple[torch.Tensor, torch.Tensor] | None = None
        self._scal: dict[int, torch.Tensor] = {}  # id(potential) -> exp(potential - reference)
        self.pending: list[tuple] = []  # gradient terms deposited by products with P
        self.version = -1  # the buffer's version after the forward pass (set by _stamp)
        self.fs: list[torch.Tensor] = []  # f_1..f_T
        self.gs: list[torch.Tensor] = []  # g_0..g_T
        self.fhs: list[torch.Tensor] = []  # fh_t: potentials of the stages A_t (fs w/o marginals)
        self.ghs: list[torch.Tensor] = []  # gh_t: potentials of the stages B_t (gs w/o marginals)
        self.f_star = self.g_last = None
        self.path = ""  # which forward path ran: rowmax | B1 | log | online
        self.alpha: torch.Tensor | None = None  # [m] row maxima of L0 (a gauge, see the class)
        self.clamp = False  # whether some rounding-negative d needs the clamp d >= 0
        self._blocks: dict[str, torch.Tensor] = {}  # reusable [rows, n] work blocks

    # ------------------------------------------------------------------------------ blocks
    def _row_spans(self) -> Iterator[tuple[int, int]]:
        return spans(self.m, self.rows)

    def _tiles(self, i0: int, i1: int) -> Iterator[tuple[int, int]]:
        """Cache-sized sub-spans of the row span ``i0:i1`` (absolute row indices)."""
        return spans(i1, self.tile, start=i0)

    def block(self, name: str, i0: int, i1: int) -> torch.Tensor:
        """Reusable ``[i1 - i0, n]`` work block ``name`` (``"work"``, ``"acc"`` or ``"tile"``, the
        last of at most :attr:`tile` rows).

        Fresh block-sized temporaries cost page faults, and glibc keeps freed ones in its heap,
        which would make the resident memory of the online path grow with ``m * n``.
        """
        if name not in self._blocks:
            rows = min(self.tile if name == "tile" else self.rows, self.m)
            self._blocks[name] = torch.empty(rows, self.n, dtype=self.xc.dtype, device=self.device)
        return self._blocks[name][: i1 - i0]

    def _compute_block(self, i0: int, i1: int, out: torch.Tensor) -> torch.Tensor:
        """Rows ``i0:i1`` of the shifted log kernel ``L0 - alpha`` from the features (one GEMM)."""
        blk = torch.mm(self.xa[i0:i1], self.ya.T, out=out)
        if self.clamp:
            blk.clamp_max_(0.0)
        return blk.sub_(self.alpha[i0:i1, None])

    def log_block(self, i0: int, i1: int) -> torch.Tensor:
        """Rows ``i0:i1`` of ``L0 - alpha`` in the ``work`` block (free to modify in place)."""
        out = self.block("work", i0, i1)
        if self.buf is not None and self.mode == "log":
            return out.copy_(self.buf[i0:i1])
        return self._compute_block(i0, i1, out)

    def _set_ref(self, mode: str, ref) -> None:
        self.mode, self.ref, self._scal = mode, ref, {}

    def _scaling(self, v: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        key = id(v)
        if key not in self._scal:
            self._scal[key] = vexp(v - r)
        return self._scal[key]

    def scalings(self, f: torch.Tensor, g: torch.Tensor):
        """``(a, b)`` with ``exp(L0 + f + g) = diag(a) buf diag(b)`` (exp mode)."""
        return self._scaling(f, self.ref[0]), self._scaling(g, self.ref[1])

    def stage_block(self, f: torch.Tensor, g: torch.Tensor, i0: int, i1: int) -> torch.Tensor:
        """Rows ``i0:i1`` of ``exp(L0 + f + g)``: a view of the buffer if it holds exactly that,
        else the ``work`` block (valid until the next call).
        """
        if self.mode == "exp":
            if f is self.ref[0] and g is self.ref[1]:
                return self.buf[i0:i1]
            a, b = self.scalings(f, g)
            out = torch.mul(self.buf[i0:i1], a[i0:i1, None], out=self.block("work", i0, i1))
            return out.mul_(b[None, :])
        blk = self.log_block(i0, i1).add_(f[i0:i1, None])
        return exp_(blk.add_(g[None, :]))

    # --------------------------------------------------------------------- filling the buffer
    def build(self, shift: bool) -> torch.Tensor:
        """Compute the shifted kernel and return ``f_1 = -LSE_j(L0 - alpha)``.

        The first call (``shift=True``) also sets ``alpha``, the row maxima of ``L0``; with a
        buffer, the buffer then holds ``exp(L0 - alpha)`` (exp mode, reference ``(0, 0)``).
        ``shift=False`` (fallbacks, buffer only) refills it with ``L0 - alpha`` (log mode) and
        returns garbage for ``f_1``, which the caller already has.
        """
        dt, dev = self.xc.dtype, self.device
        f1 = torch.empty(self.m, dtype=dt, device=dev)
        rowsum = torch.empty(self.m, dtype=dt, device=dev)
        first = self.alpha is None
        if first:
            self.alpha = torch.zeros(self.m, dtype=dt, device=dev)
            self.clamp = self.sync_free  # the clamp is a no-op where d >= 0: no need to look
        for i0, i1 in self._row_spans():
            out = self.block("work", i0, i1) if self.buf is None else self.buf[i0:i1]
            if first:
                blk = torch.mm(self.xa[i0:i1], self.ya.T, out=out)
                amax = blk.amax(dim=1)
                if self.clamp or bool((amax > 0).any()):  # d < 0 by rounding: clamp d >= 0
                    self.clamp = True
                    amax.clamp_max_(0.0)
                self.alpha[i0:i1] = amax
            else:
                blk = self._compute_block(i0, i1, out=out)
            if self.buf is None or self.sync_free:  # log mode: f_1 from an LSE per row
                if first:
                    if self.clamp:
                        blk.clamp_max_(0.0)
                    blk.sub_(amax[:, None])
                lse_in = blk if self.buf is None else self.block("work", i0, i1).copy_(blk)
                f1[i0:i1] = -lse_rows_(lse_in)
                continue
            for t0, t1 in self._tiles(i0, i1):  # the elementwise chain, one tile in cache
                tile = blk[t0 - i0 : t1 - i0]
                if first:
                    if self.clamp:
                        tile.clamp_max_(0.0)
                    tile.sub_(self.alpha[t0:t1, None])
                if shift:
                    torch.sum(exp_(tile), dim=1, out=rowsum[t0:t1])
        if shift and self.buf is not None and not self.sync_free:
            f1 = -vlog(rowsum)
            zeros = (
                torch.zeros(self.m, dtype=dt, device=dev),
                torch.zeros(self.n, dtype=dt, device=dev),
            )
            self._set_ref("exp", zeros)
        else:
            self._set_ref("log", None)
        return f1

    def absorb_columns(self, f1: torch.Tensor) -> torch.Tensor:
        """From ``L0`` in the buffer: return ``g_1`` and store ``B_1 = exp(L0 + f_1 + g_1)``.

        Works in column blocks in the log domain, so no column is lost to underflow.
        """
        g1 = torch.empty(self.n, dtype=self.xc.dtype, device=self.device)
        for j0, j1 in spans(self.n, self.cols):
            blk = self.buf[:, j0:j1] + f1[:, None]  # [m, c]
            cmax = blk.amax(dim=0)
            csum = exp_(blk.sub_(cmax)).sum(dim=0)
            g1[j0:j1] = -(cmax + vlog(csum))
            self.buf[:, j0:j1] = blk.div_(csum)
        self._set_ref("exp", (f1, g1))
        return g1

    def rebase(self, f: torch.Tensor, g: torch.Tensor) -> None:
        """Make the buffer ``exp(L0 + f + g)`` in place (exact when every stage fits it)."""
        if self.mode == "exp":
            a, b = self.scalings(f, g)
        for i0, i1 in self._tiles(0, self.m):
            blk = self.buf[i0:i1]
            if self.mode == "exp":
                blk.mul_(b[None, :]).mul_(a[i0:i1, None])
            else:
                exp_(blk.add_(f[i0:i1, None]).add_(g[None, :]))
        self._set_ref("exp", (f, g))
        self.contract_ref = (f, g)

    # -------------------------------------------------------------------- LSEs and products
    def check(self, f: torch.Tensor, g: torch.Tensor) -> None:
        """Raise :class:`_OutOfRange` if the exp mode cannot represent stage ``(f, g)``."""
        if self.mode == "exp" and not _fits(f, g, self.ref):
            raise _OutOfRange

    def row_lse(self, g: torch.Tensor) -> torch.Tensor:
        """``LSE_j(L0_ij + g_j)`` ``[m]``."""
        if self.mode == "exp":
            db = g - self.ref[1]
            if not float(db.max()) <= _limit(db.dtype):
                raise _OutOfRange
            return vlog(torch.mv(self.buf, vexp(db))).sub_(self.ref[0])
        out = torch.empty(self.m, dtype=self.xc.dtype, device=self.device)
        for i0, i1 in self._row_spans():
            out[i0:i1] = lse_rows_(self.log_block(i0, i1).add_(g[None, :]))
        return out

    def col_lse(self, f: torch.Tensor) -> torch.Tensor:
        """``LSE_i(L0_ij + f_i)`` ``[n]`` (online over row blocks in the log domain)."""
        if self.mode == "exp":
            da = f - self.ref[0]
            if not float(da.max()) <= _limit(da.dtype):
                raise _OutOfRange
            return vlog(torch.mv(self.buf.T, vexp(da))).sub_(self.ref[1])
        cmax = torch.full((self.n,), -torch.inf, dtype=self.xc.dtype, device=self.device)
        csum = torch.zeros(self.n, dtype=self.xc.dtype, device=self.device)
        for i0, i1 in self._row_spans():
            blk = self.log_block(i0, i1).add_(f[i0:i1, None])
            new = torch.maximum(cmax, blk.amax(dim=0))
            csum = csum * vexp(cmax - new) + exp_(blk.sub_(new)).sum(dim=0)
            cmax = new
        return cmax + vlog(csum)

    def mv(self, f: torch.Tensor, g: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        """``exp(L0 + f + g) @ v`` for ``v`` ``[n]`` or ``[n, k]``."""
        if self.mode == "exp":
            a, b = self.scalings(f, g)
            if v.ndim == 1:
                return torch.mv(self.buf, b * v).mul_(a)
            return (self.buf @ (b[:, None] * v)).mul_(a[:, None])
        out = v.new_empty((self.m, *v.shape[1:]))
        for i0, i1 in self._row_spans():
            out[i0:i1] = self.stage_block(f, g, i0, i1) @ v
        return out

    def rmv(self, f: torch.Tensor, g: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """``exp(L0 + f + g)^T @ u`` for ``u`` ``[m]`` or ``[m, k]``."""
        if self.mode == "exp":
            a, b = self.scalings(f, g)
            if u.ndim == 1:
                return torch.mv(self.buf.T, a * u).mul_(b)
            return (self.buf.T @ (a[:, None] * u)).mul_(b[:, None])
        out = u.new_zeros((self.n, *u.shape[1:]))
        for i0, i1 in self._row_spans():
            out += self.stage_block(f, g, i0, i1).T @ u[i0:i1]
        return out

    # ----------------------------------------------------------------------------- forward
    def forward(self, n_iter: int) -> None:
        """Run the Sinkhorn iterations, keeping the potentials of every stage.

        Fast path: exp mode on ``exp(L0 - rowmax)``. If a stage leaves its exact range: exp
        mode on ``B_1`` (built in the log domain); if that fails too: log mode. Sync-free
        kernels (GPU) run in log mode from the start: no range check, no host read.
        """
        g0 = torch.zeros(self.n, dtype=self.xc.dtype, device=self.device)
        fh1 = self.build(shift=True)
        self.path = "online" if self.buf is None else "log" if self.sync_free else "rowmax"
        if self.log_b is not None:  # the first row normalization is that of K diag(b)
            g0 = self.log_b
            try:
                fh1 = -self.row_lse(g0)
            except _OutOfRange:  # weights beyond the exact range: log mode throughout
                self.build(shift=False)
                self.path = "log"
                fh1 = -self.row_lse(g0)
        f1 = _plus(fh1, self.log_a)
        if n_iter == 0:
            self.fs, self.gs, self.fhs, self.ghs, self.f_star = [], [g0], [], [g0], fh1
        else:
            try:
                self._iterate(fh1, f1, -self.col_lse(f1), g0, n_iter)
            except _OutOfRange:  # only with a buffer: the online kernel is in log mode
                self.build(shift=False)
                gh1 = self.absorb_columns(f1)
                self.path = "B1"
                try:
                    self._iterate(fh1, f1, gh1, g0, n_iter)
                except _OutOfRange:
                    self.build(shift=False)
                    self.path = "log"
                    self._iterate(fh1, f1, gh1, g0, n_iter)
        self.g_last = self.gs[-1]
        self._choose_reference()

    def _iterate(self, fh1, f1, gh1, g0, n_iter: int) -> None:
        """Iterations 2..T and the final row normalization from the first one's potentials
        (``fh1``/``f1``: before/after the row marginal, ``gh1``: before the column marginal)."""
        fhs, fs, ghs, gs = [fh1], [f1], [g0, gh1], [g0, _plus(gh1, self.log_b)]
        self.check(fh1, g0)
        self.check(f1, gh1)
        for _ in range(2, n_iter + 1):
            fhs.append(-self.row_lse(gs[-1]))
            self.check(fhs[-1], gs[-1])
            fs.append(_plus(fhs[-1], self.log_a))
            ghs.append(-self.col_lse(fs[-1]))
            self.check(fs[-1], ghs[-1])
            gs.append(_plus(ghs[-1], self.log_b))
        f_star = -self.row_lse(gs[-1])
        self.check(f_star, gs[-1])
        self.fhs, self.fs, self.ghs, self.gs, self.f_star = fhs, fs, ghs, gs, f_star

    def stages(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Potentials of every stage matrix: ``A_1, B_1, ..., A_T, B_T, P``."""
        out = []
        for t, f in enumerate(self.fs, start=1):
            out += [(self.fhs[t - 1], self.gs[t - 1]), (f, self.ghs[t])]
        return [*out, (self.f_star, self.g_last)]

    def _choose_reference(self) -> None:
        """Pick the reference of the final contraction pass (``None``: one exp per stage)."""
        if self.mode == "exp":  # every stage was checked against it
            self.contract_ref = self.ref
        elif self.sync_free:  # checking a reference would read the potentials on the host
            self.contract_ref = None
        else:
            stages = self.stages()
            cands = [(self.f_star, self.g_last)] + ([(self.fs[0], self.ghs[1])] if self.fs else [])
            for cand in cands:
                if all(_fits(f, g, cand) for f, g in stages):
                    self.contract_ref = cand
                    break

    def make_final(self) -> bool:
        """Turn the buffer into ``P`` itself if that is exact; return whether it holds ``P``."""
        final = (self.f_star, self.g_last)
        if self.buf is None or self.sync_free:  # log-mode buffer: L0 is needed for backward
            return False
        if self.mode == "exp" and self.ref[0] is final[0] and self.ref[1] is final[1]:
            return True
        if self.mode == "log" and self.contract_ref is not None:
            ok = self.contract_ref[0] is final[0]
        else:
            ok = all(_fits(f, g, final) for f, g in self.stages())
        if ok:
            self.rebase(*final)
        return ok

    # ---------------------------------------------------------------------------- backward
    def backward(self, fbar: torch.Tensor, gbar: torch.Tensor):
        """Gradients w.r.t. ``(xc, yc, scale)`` from those of ``(f_*, g_T)`` and the deposits
        (:func:`rfmnet.fmap.sinkhorn.sweep.reverse_sweep`)."""
        return reverse_sweep(self, fbar, gbar)
