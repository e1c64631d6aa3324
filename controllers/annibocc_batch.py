"""ANNIBOCC for N rigs at once: the readable numpy form of the law.

Zhao et al. (2023), eqs. (16), (26), (27) (derivation in :mod:`controllers.annibocc`), with
the equations of :mod:`controllers.annibocc_law` and :func:`controllers.model.eq7` applied
to arrays that hold one entry per rig: states (N, 4) -> u_d (N, 2), weights (N, n, 2). All
rigs share one nominal model (the controller's belief); their plants may differ. The
single-rig :class:`controllers.ANNIBOCC` keeps its state in one rig of this class and runs
the same functions on floats; where numba is installed both run the compiled step of
:mod:`controllers._annibocc_kernel` instead. On either backend every rig of this class is,
bit for bit, the single-rig law fed the same states (``tests/test_controllers_one_step.py``).
With ``nthread > 1`` the compiled step runs on chunks of rigs that the calling thread and
helper threads claim in turn (:func:`run_chunks`; the kernel releases the GIL), each rig the
floats of one call (``tests/test_batch_threads.py``).
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from controllers import _annibocc_kernel
from controllers.annibocc_law import (
    DIAGNOSTICS,
    ANNIBOCCGains,
    breach_error,
    breached,
    control_input,
    diagnostics,
    law_constants,
    lyapunov,
    network_output,
    tracking_errors,
    updated_weights,
    weight_norm2,
)
from controllers.base import ControlOutput, Reference, check_dt, json_ready
from controllers.batch_base import reference_columns
from controllers.errors import NonFiniteOutput
from controllers.model import HeliModel, eq7
from controllers.rbf import activations

__all__ = ["BatchANNIBOCC", "kernel_error", "run_chunks"]

#: Fewest rigs per chunk of a threaded compiled step (below, a thread's hand-off costs more
#: than the rows it takes over).
MIN_CHUNK_RIGS = 64
#: Chunks per thread of a threaded compiled step (the threads claim them in turn).
CHUNKS_PER_THREAD = 4
#: The precedence of the compiled step's return codes across chunks: its phases' order
#: (finite state first, then the breach check, then the output).
_PHASE = {4: 0, 1: 1, 2: 1, 3: 2}


def run_chunks(pool: ThreadPoolExecutor | None, helpers: int, work: Callable[[int], Any],
               n_chunks: int) -> list[Any]:
    """``[work(0), ..., work(n_chunks - 1)]``, the chunks claimed in turn by the calling
    thread and ``helpers`` threads of ``pool``.

    The calling thread works too, and waits only for chunks a helper has claimed: a helper
    that starts late (a loaded machine) finds nothing left and ends without touching
    anything. An exception of ``work`` is raised here (the lowest chunk's), after every
    claimed chunk has finished.
    """
    results: list[Any] = [None] * n_chunks
    claim = itertools.count().__next__   # atomic under the GIL
    done = threading.Condition()
    left = [n_chunks]

    def drain() -> None:
        while (i := claim()) < n_chunks:
            try:
                r = work(i)
            except BaseException as exc:  # noqa: BLE001 - re-raised by the calling thread
                r = exc
            with done:
                results[i] = r
                left[0] -= 1
                if not left[0]:
                    done.notify_all()

    if pool is not None:
        for _ in range(helpers):
            pool.submit(drain)
    drain()
    with done:
        while left[0]:
            done.wait()
    for r in results:
        if isinstance(r, BaseException):
            raise r
    return results


def kernel_error(name: str, k: Any, code: int, t: float, z1p: Any, z1y: Any, *,
                 name_rig: bool) -> Exception:
    """The error of a compiled step's return code (see :mod:`controllers._annibocc_kernel`),
    from the rigs' tracking errors ``z1`` (floats or one entry per rig)."""
    if code == 4:
        return NonFiniteOutput(name, "measured_state", t)
    if code == 3:
        return NonFiniteOutput(name, "u_d", t)
    return breach_error(k, z1p, z1y, t, name_rig=name_rig)


class BatchANNIBOCC:
    """ANNIBOCC over ``n_rigs`` rigs.

    Parameters
    ----------
    model
        Nominal model shared by all rigs (fixed at construction).
    dt
        Control period, s.
    n_rigs
        Number of rigs N.
    rng
        Optional generator for random RBF centres (shared by all rigs).
    initial_weights
        W(0), shape (n, 2) (same for every rig) or (N, n, 2); ``None`` = zeros.
    backend
        ``"numpy"``, ``"numba"`` (the compiled step of :mod:`controllers._annibocc_kernel`,
        the same law to round-off; needs the ``fast`` extra) or ``"auto"`` (default: numba
        where installed).
    nthread
        Threads of the compiled step, the caller's included (default 1): the rigs are split
        into chunks of at least :data:`MIN_CHUNK_RIGS` that the threads claim in turn (as
        ``mujoco.batch`` spreads its simulations), each rig the same floats as on one thread.
        The numpy backend runs on the calling thread.
    diagnostics
        ``True`` (default): every step also gives the 17 diagnostics of each rig
        (:data:`~controllers.annibocc_law.DIAGNOSTICS`). ``False``, for a caller that reads
        only ``u_d`` (``heli2dof sweep``): the compiled step computes neither them nor the
        weights' norm, and :meth:`compute` returns no diagnostics; ``u_d``, the weights and
        every error are the same floats (``tests/test_sweep_lean.py``). The numpy backend
        computes them either way.
    **gains
        Fields of :class:`~controllers.annibocc_law.ANNIBOCCGains`; unknown keywords raise
        ``TypeError``.

    Notes
    -----
    A numpy step is a fixed sequence of whole-array operations on (N,) columns with the
    functions of :mod:`controllers.annibocc_law`: the RBF exponents of every rig (one
    vector-matrix product per rig, :meth:`~controllers.rbf.RBFNetwork.exponents`), the
    activations in place, ``W^T S`` as one dot product per rig and axis, eq. (26) on (N,)
    vectors and the weight update of eq. (27). ``weights`` is an (N, n, 2) view of an
    (N, 2, n) store (so that the per-node loops run over contiguous memory).
    """

    name = "annibocc"
    #: The constructor takes ``nthread`` (the sweep passes its batch's thread count).
    threaded = True
    #: The constructor takes ``diagnostics=False`` (the sweep, which reads only ``u_d``).
    lean = True

    def __init__(self, model: HeliModel, dt: float, n_rigs: int, *,
                 rng: np.random.Generator | None = None,
                 initial_weights: np.ndarray | None = None, backend: str = "auto",
                 nthread: int = 1, diagnostics: bool = True, **gains: Any) -> None:
        self.backend = _annibocc_kernel.resolve_backend(backend)
        if int(n_rigs) < 1:
            raise ValueError(f"n_rigs must be >= 1, got {n_rigs}")
        if int(nthread) < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        self.model = model
        self.dt = check_dt(dt)
        self.n_rigs = int(n_rigs)
        self.gains = ANNIBOCCGains(**gains)
        self.constants = law_constants(model, self.gains, self.dt)
        self.network = self.gains.network(model, rng)
        n = self.network.n
        shape = (self.n_rigs, n, 2)
        w0 = np.zeros(shape) if initial_weights is None else np.array(initial_weights, float)
        if w0.shape not in (shape, shape[1:]):
            raise ValueError(f"initial_weights must have shape {shape[1:]} or {shape}, got "
                             f"{w0.shape}")
        self._w0 = np.broadcast_to(w0, shape).copy()
        nr = self.n_rigs
        self._wt = np.empty((nr, 2, n))              # W stored as (N, 2, n)
        self._wt.transpose(0, 2, 1)[...] = self._w0
        self.u_prev = np.zeros((nr, 2))
        self._w_next = np.empty((nr, 2, n))          # the compiled step's W(k+1), u_d
        self._u_next = np.zeros((nr, 2))             # before they are committed
        d = self.network.dim
        self._feat = np.empty((nr, 2 * d + 1))       # [zeta, zeta*zeta, 1] per rig
        self._feat[:, 2 * d] = 1.0
        self._s = np.empty((nr, n))                  # S(zeta) per rig
        self._record = self.constants.record()
        self._feat_t = self.network.features_t.copy()   # writeable: one numba signature
        self.nthread = int(nthread) if self.backend == "numba" else 1
        self.diagnostics = bool(diagnostics)
        #: the compiled step's diagnostics rows: (N, 17), or (N, 0) without them
        self._diag_size = DIAGNOSTICS.size if self.diagnostics else 0
        self._bounds = _chunk_bounds(self.n_rigs, self.nthread)
        #: every rig's reference [y_d, yd_dot, yd_ddot] (3, N, 2), rewritten every step
        self._ref = np.empty((3, nr, 2))
        self._bind_views()

    def _bind_views(self) -> None:
        """The (N, 1, ...) views of the features and activations that the numpy step writes
        through, and no thread pool yet (made at the first threaded step): at construction,
        and after a copy or an unpickling (a pickled view is a copy of its own, a pool is
        not picklable)."""
        self._feat3, self._s3 = self._feat[:, None, :], self._s[:, None, :]
        self._pool: ThreadPoolExecutor | None = None
        b = self._bounds
        #: per chunk, its rows of the arrays that stay (the reference, S, u_prev, u_next)
        self._chunk_rows = [tuple(a[b[i]:b[i + 1]] for a in (*self._ref, self._s,
                                                             self.u_prev, self._u_next))
                            for i in range(len(b) - 1)]

    def __getstate__(self) -> dict[str, Any]:
        """The law without its views and threads: ``pickle`` and ``copy.deepcopy`` work
        after a step, and the copy steps as the original does."""
        state = self.__dict__.copy()
        for name in ("_feat3", "_s3", "_pool", "_chunk_rows"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("diagnostics", True)            # a law pickled before the flag
        state.setdefault("_diag_size", DIAGNOSTICS.size)
        self.__dict__.update(state)
        self._bind_views()

    @property
    def weights(self) -> np.ndarray:
        """W of every rig, shape (N, n, 2) (a view: writing to it changes the weights)."""
        return self._wt.transpose(0, 2, 1)

    @weights.setter
    def weights(self, value: np.ndarray) -> None:
        self._wt.transpose(0, 2, 1)[...] = value

    def reset(self) -> None:
        """Every rig's W back to W(0) and its previous input to 0."""
        self.weights[...] = self._w0
        self.u_prev[...] = 0.0

    def step(self, t: float, x: np.ndarray, reference: Reference, *,
             name_rig: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """One step for all rigs: ``(u_d (N, 2), diagnostics (N, 17))``, both new arrays.

        ``x`` is a float (N, 4) array, checked finite; the diagnostics are packed as
        :data:`~controllers.annibocc_law.DIAGNOSTICS` (without :attr:`diagnostics`, the
        compiled step gives an (N, 0) array). ``name_rig=False`` leaves the rig out of a
        :class:`ConstraintBreach` (the single-rig controller). On an error nothing is
        committed.
        """
        if self.backend == "numba":
            return self._step_kernel(t, x, reference, name_rig)
        if not np.isfinite(x).all():
            raise NonFiniteOutput(self.name, "measured_state", t)
        k = self.constants
        th, ps, thd, psd = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
        ydp, ydy, vdp, vdy, adp, ady = reference_columns(reference)
        z1p, alp, z2p, aldp = tracking_errors(k.c1p, th, thd, ydp, vdp, adp)
        z1y, aly, z2y, aldy = tracking_errors(k.c1y, ps, psd, ydy, vdy, ady)
        bp, by = breached(k, z1p, z1y)
        if bp.any() or by.any():
            raise breach_error(k, z1p, z1y, t, name_rig=name_rig)
        feat, s = self._feat, self._s
        feat[:, 0:4] = x
        feat[:, 4] = aldp
        feat[:, 5] = aldy
        feat[:, 6:8] = self.u_prev
        np.multiply(feat[:, :8], feat[:, :8], out=feat[:, 8:16])
        self.network.exponents(self._feat3, self._s3)
        activations(s)
        nn = network_output(self._wt, s)
        f0, f1, m00, m01, m10, m11 = eq7(k, np.sin(th), np.cos(th), thd, psd)
        vp, vy, u0, u1 = control_input(k, z1p, z1y, z2p, z2y, f0, f1, m00, m01, m10, m11,
                                       nn[:, 0], nn[:, 1])
        u_d = np.stack([u0, u1], axis=1)
        if not np.isfinite(u_d).all():
            raise NonFiniteOutput(self.name, "u_d", t)
        b = np.stack([k.gain * z2p, k.gain * z2y], axis=1)
        updated_weights(k.decay, self._wt, self._s3, b[:, :, None], out=self._wt)  # in place
        w_norm = np.sqrt(weight_norm2(self._wt))
        self.u_prev[...] = u_d
        diag = np.empty((self.n_rigs, DIAGNOSTICS.size))
        for j, value in enumerate(diagnostics(k, z1p, z1y, z2p, z2y, alp, aly, aldp, aldy, vp,
                                              vy, nn[:, 0], nn[:, 1], w_norm,
                                              lyapunov(k, z1p, z1y, z2p, z2y))):
            diag[:, j] = value
        return u_d, diag

    def _step_kernel(self, t: float, x: np.ndarray, reference: Reference,
                     name_rig: bool) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` through the compiled batched step (same law, same contracts)."""
        n = self.n_rigs
        ref = self._ref      # the rows of every rig, in the law's own buffer (no broadcast)
        rows = (reference.y_d, reference.yd_dot, reference.yd_ddot)
        if all(np.shape(a) == (2,) for a in rows):   # shared: one compiled copy
            _annibocc_kernel.reference_rows(ref, *(np.asarray(a, dtype=float) for a in rows))
        else:
            ref[0], ref[1], ref[2] = rows
        yd, vd, ad = ref
        diag = np.empty((n, self._diag_size))
        if len(self._bounds) > 2:
            code, rig = self._chunked_kernel(x, diag)
        else:
            code, rig = _annibocc_kernel.annibocc_batch_step(
                x, yd, vd, ad, self._record, self._wt, self._feat_t, self._s,
                self.u_prev, self._w_next, self._u_next, diag, self.diagnostics)
        if code:
            z1 = x[:, :2] - yd
            raise kernel_error(self.name, self.constants, code, t, z1[:, 0], z1[:, 1],
                               name_rig=name_rig)
        self._wt, self._w_next = self._w_next, self._wt      # W(k+1) in, no copy
        return self.u_prev.copy(), diag

    def _chunked_kernel(self, x: np.ndarray, diag: np.ndarray) -> tuple[int, int]:
        """The compiled batched step on the chunks of :attr:`nthread` threads (the reference
        in ``_ref``): ``(code, rig)`` as one call over every rig gives (its phases' order,
        then the lowest rig); on a code nothing is committed (the chunks that finished get
        their ``u_prev`` back)."""
        bounds = self._bounds
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.nthread - 1, thread_name_prefix="annibocc")
        u_before = self.u_prev.copy()
        wt, w_next, kept = self._wt, self._w_next, self._chunk_rows
        record, feat_t, step = self._record, self._feat_t, _annibocc_kernel.annibocc_batch_step
        full = self.diagnostics

        def chunk(i: int) -> tuple[int, int]:
            a, b = bounds[i], bounds[i + 1]
            yds, vds, ads, s, u_prev, u_next = kept[i]
            return step(x[a:b], yds, vds, ads, record, wt[a:b], feat_t, s, u_prev, w_next[a:b],
                        u_next, diag[a:b], full)

        results = run_chunks(self._pool, self.nthread - 1, chunk, len(bounds) - 1)
        failed = [(_PHASE[code], bounds[i] + rig, code)
                  for i, (code, rig) in enumerate(results) if code]
        if not failed:
            return 0, -1
        self.u_prev[...] = u_before
        _, rig, code = min(failed)
        return code, rig

    def close(self) -> None:
        """End the threads of a threaded step (a later step starts them again)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def compute(self, t: float, measured_state: np.ndarray,
                reference: Reference) -> ControlOutput:
        """One step for all rigs.

        Parameters
        ----------
        t
            Time, s.
        measured_state
            States, shape (N, 4): ``[theta, psi, theta_dot, psi_dot]`` per rig.
        reference
            A :class:`Reference` whose arrays have shape (2,) (shared) or (N, 2).

        Returns
        -------
        ControlOutput
            ``u_d`` of shape (N, 2); the diagnostics of
            :data:`~controllers.annibocc_law.DIAGNOSTICS`, one row per rig (``z1, z2, alpha,
            alpha_dot, v, nn_output, z1_over_ka`` (N, 2), ``w_norm, V, V_w`` (N,)), or none
            (an empty dict) without :attr:`diagnostics`. All are new arrays (the controller
            keeps no reference to them).
        """
        x = np.asarray(measured_state, dtype=float)
        if x.shape != (self.n_rigs, 4):
            raise ValueError(f"measured_state must have shape ({self.n_rigs}, 4), got {x.shape}")
        u_d, diag = self.step(t, x, reference)
        if not self.diagnostics:
            return ControlOutput(u_d)
        return ControlOutput(u_d, DIAGNOSTICS.unpack(diag))

    def describe(self) -> dict[str, Any]:
        """Gains and settings (JSON-ready)."""
        return json_ready({"name": self.name, "dt": self.dt, "n_rigs": self.n_rigs,
                           **self.gains.as_dict(), "rbf": self.network.describe()})


def _chunk_bounds(n_rigs: int, nthread: int) -> tuple[int, ...]:
    """Row bounds of the chunks of a step on ``nthread`` threads: ``(0, n_rigs)`` for one
    thread or too few rigs, else up to :data:`CHUNKS_PER_THREAD` chunks per thread of at
    least :data:`MIN_CHUNK_RIGS` rigs, as equal as whole rigs allow."""
    chunks = min(nthread * CHUNKS_PER_THREAD, n_rigs // MIN_CHUNK_RIGS) if nthread > 1 else 1
    chunks = max(1, chunks)
    return tuple(int(b) for b in np.linspace(0, n_rigs, chunks + 1).round())
