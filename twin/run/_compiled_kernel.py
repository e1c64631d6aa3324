"""The compiled single-rig closed loop's chunk (numba, ``fast`` extra): see
:mod:`twin.run.compiled`.

:func:`run_chunk` runs up to ``count`` control steps of the ANNIBOCC law on one ideal
``sim:`` twin without returning to Python: per step the sample's read (the true state, the
encoders' report), the SafeRig layer's envelope test, the law's compiled step
(:func:`controllers._annibocc_kernel.annibocc_step`, called, not copied), the layer's clamp,
the twin's period (the servos' ``ctrl``, the backlash follower clamped into the motors
before each physics step, ``mj_step`` called through its C symbol), the twin's failure
test (MuJoCo's warning counters, finite velocities) and the encoders' next report, then the
run log's row. Each is the same IEEE operations in the same order as the Python path it
stands for (:meth:`twin.plant.twin.Twin.step`, :meth:`twin.hal.safety.SafeRig.read` and
``write``, :meth:`twin.run.runlog.RunLog.put_step`; no fast-math): the same floats.

Return ``(code, j)``: :data:`DONE` (all ``count`` steps), :data:`TO_PYTHON` (step ``j``
left undone, nothing of it committed: the envelope's fast test failed, the law returned an
error code, or the time was not the tabulated one; the Python step decides and raises) or
:data:`UNSTABLE` (step ``j``'s periods ran and the twin's failure test fired: the caller
commits the twin's state and lets the twin raise).
"""

from __future__ import annotations

import math

from controllers import _annibocc_kernel
from controllers._annibocc_kernel import annibocc_step
from controllers._jit_cache import keyed, source_digest
from twin.plant.sensor import filtered_rate, quantise

__all__ = ["AVAILABLE", "DONE", "TO_PYTHON", "UNSTABLE", "SOURCES", "run_chunk", "call_step"]

try:  # optional dependency: the 'fast' extra
    import numba
    from llvmlite import ir
    from numba.extending import intrinsic
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

AVAILABLE = numba is not None and annibocc_step is not None
#: The files the chunk is built from: this one, the encoders' and the law's step's own
#: (numba links them into the chunk's cache entry; every function here is keyed on their
#: digest, :mod:`controllers._jit_cache`, so an edit of any of them recompiles the chunk).
SOURCES = (__name__, "twin.plant.sensor", *_annibocc_kernel.SOURCES)
DONE, TO_PYTHON, UNSTABLE = 0, 1, 2

#: ``ints`` of :func:`run_chunk` (:meth:`twin.plant.twin.Twin.compiled_plan`).
(I_THETA, I_PSI, I_THETA_DOT, I_PSI_DOT, I_SERVO_P, I_SERVO_Y, I_MOTOR_P, I_MOTOR_Y,
 I_DRIVE_P, I_SLACK_P, I_DRIVE_Y, I_SLACK_Y, I_SUBSTEPS, I_QUANTISED) = range(14)
#: ``floats`` of :func:`run_chunk`.
F_VP, F_VY, F_DT, F_RES_P, F_RES_Y, F_GAIN, F_PERIOD = range(7)
#: ``state`` of :func:`run_chunk`: the twin's time, tau, u_d and encoder report, the
#: layer's saturated flag, the last command sent.
(S_TIME, S_TAU_P, S_TAU_Y, S_UD_P, S_UD_Y, S_M0, S_M1, S_M2, S_M3, S_SAT, S_SENT_P,
 S_SENT_Y) = range(12)
STATE_SIZE = 12


if AVAILABLE:
    _DIGEST = source_digest(*SOURCES)

    def _jit(func):  # noqa: ANN001, ANN202 - a function, its dispatcher
        """``numba.njit(cache=True, nogil=True)`` keyed on :data:`SOURCES`' digest."""
        return numba.njit(cache=True, nogil=True)(keyed(func, _DIGEST))

    @intrinsic
    def call_step(typingctx, fn, m, d):  # noqa: ANN001, ANN202 - numba's intrinsic protocol
        """``fn(m, d)`` for the address ``fn`` of a C function ``void (void *, void *)``
        (MuJoCo's ``mj_step``) and the addresses of an ``mjModel`` and an ``mjData``: an
        indirect call, so that the compiled code holds no address and can be cached."""
        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
            ptr = ir.IntType(8).as_pointer()
            kind = ir.FunctionType(ir.VoidType(), [ptr, ptr])
            target = builder.inttoptr(args[0], kind.as_pointer())
            builder.call(target, [builder.inttoptr(args[1], ptr), builder.inttoptr(args[2], ptr)])
            return context.get_dummy_value()
        return numba.types.void(numba.types.intp, numba.types.intp, numba.types.intp), codegen

    _quantise, _filtered_rate = _jit(quantise), _jit(filtered_rate)
else:  # pragma: no cover
    call_step = None


def _report(angle, rate, last_angle, last_rate, resolution, gain, period):  # noqa: ANN001, ANN202
    """:func:`twin.plant.sensor.next_report` of one channel (its ``_pick`` as a branch)."""
    if resolution > 0:
        reading = _quantise(angle, resolution)
        return reading, _filtered_rate(last_rate, reading, last_angle, gain, period)
    return angle, rate


def _clamp(u, lo, hi):  # noqa: ANN001, ANN202
    """``lo if u < lo else (hi if u > hi else u)``: SafeRig's and the twin's clamp."""
    return lo if u < lo else (hi if u > hi else u)


def _failed(warn, warn_seen, qvel):  # noqa: ANN001, ANN202
    """Twin.step's test: a warning counter moved, or ``sum(qvel)`` is not finite."""
    for q in range(warn.shape[0]):
        if warn[q] != warn_seen[q]:
            return True
    total = 0.0
    for q in range(qvel.shape[0]):
        total += qvel[q]
    return not math.isfinite(total)


def _period(fn, m, d, qpos, ctrl, ints, floats, w0, w1, time):  # noqa: ANN001, ANN202
    """:meth:`Twin.step`'s periods for the command ``w0, w1`` (finite): ``(tau0, tau1,
    time)`` after them."""
    vp, vy, dt = floats[F_VP], floats[F_VY], floats[F_DT]
    if ints[I_SERVO_P] >= 0:
        ctrl[ints[I_SERVO_P]] = w0
        ctrl[ints[I_SERVO_Y]] = w1
    mp, my = ints[I_MOTOR_P], ints[I_MOTOR_Y]
    if ints[I_DRIVE_P] < 0:   # no gear: the command, clamped, for the whole period
        t0 = _clamp(w0, -vp, vp)
        t1 = _clamp(w1, -vy, vy)
        ctrl[mp] = t0
        ctrl[my] = t1
        for _ in range(ints[I_SUBSTEPS]):
            call_step(fn, m, d)
            time += dt
        return t0, t1, time
    t0 = t1 = 0.0
    for _ in range(ints[I_SUBSTEPS]):   # the follower (drive + slack) clamped: tau
        t0 = _clamp(qpos[ints[I_DRIVE_P]] + qpos[ints[I_SLACK_P]], -vp, vp)
        t1 = _clamp(qpos[ints[I_DRIVE_Y]] + qpos[ints[I_SLACK_Y]], -vy, vy)
        ctrl[mp] = t0
        ctrl[my] = t1
        call_step(fn, m, d)
        time += dt
    return t0, t1, time


def _inside(env, x0, x1, x2, x3):  # noqa: ANN001, ANN202
    """SafeRig.read's fast envelope test (the bounds finite: NaN and inf fail it)."""
    return (env[0] <= x0 <= env[1] and env[2] <= x1 <= env[3] and env[4] <= x2 <= env[5]
            and env[6] <= x3 <= env[7])


def _put_row(rows, i, t, x0, x1, x2, x3, th, ps, thd, psd, ref, j, u0, u1, w0, w1,
             tau0, tau1, nan):  # noqa: ANN001, ANN202
    """RunLog.put_step's row ``i`` (ROW_LAYOUT's order); the timing columns NaN here."""
    rows[i, 0] = t
    rows[i, 1] = x0
    rows[i, 2] = x1
    rows[i, 3] = x2
    rows[i, 4] = x3
    rows[i, 5] = th
    rows[i, 6] = ps
    rows[i, 7] = thd
    rows[i, 8] = psd
    for c in range(6):
        rows[i, 9 + c] = ref[j, 1 + c]
    rows[i, 15] = u0
    rows[i, 16] = u1
    rows[i, 17] = w0
    rows[i, 18] = w1
    rows[i, 19] = nan
    rows[i, 20] = nan
    rows[i, 21] = nan
    rows[i, 22] = nan
    rows[i, 23] = tau0
    rows[i, 24] = tau1


def _run_chunk(fn, m, d, qpos, qvel, ctrl, warn, warn_seen, ints, floats, state, steps,
               ref, consts, wt, feat_t, s, u_prev, rows, seq, flags, packed, i0, count,
               t_start, safe, env, lim):  # noqa: ANN001, ANN202 - compiled
    """Steps ``0 .. count-1`` of a chunk (module docstring); row ``i0 + j`` of the run
    log's block for step ``j``. ``ref`` (count, 7): each step's ``t`` and reference floats;
    ``state`` and ``steps`` (the twin's step count) are updated as each step commits."""
    nan = math.nan
    quantised = ints[I_QUANTISED] != 0
    for j in range(count):
        i = i0 + j
        th = qpos[ints[I_THETA]]
        ps = qpos[ints[I_PSI]]
        thd = qvel[ints[I_THETA_DOT]]
        psd = qvel[ints[I_PSI_DOT]]
        if quantised:
            x0, x1, x2, x3 = state[S_M0], state[S_M1], state[S_M2], state[S_M3]
        else:
            x0, x1, x2, x3 = th, ps, thd, psd
        t = state[S_TIME] - t_start
        if t != ref[j, 0] or (safe and not _inside(env, x0, x1, x2, x3)):
            return TO_PYTHON, j
        code = annibocc_step(x0, x1, x2, x3, ref[j, 1], ref[j, 2], ref[j, 3], ref[j, 4],
                             ref[j, 5], ref[j, 6], consts, wt, feat_t, s, u_prev, packed[i])
        if code != 0:
            return TO_PYTHON, j
        u0 = u_prev[0]
        u1 = u_prev[1]
        saturated = state[S_SAT]
        w0, w1, sat = u0, u1, 0.0
        if safe and not (lim[0] <= u0 <= lim[1] and lim[2] <= u1 <= lim[3]):
            w0 = _clamp(u0, lim[0], lim[1])
            w1 = _clamp(u1, lim[2], lim[3])
            sat = 1.0
        tau0, tau1 = state[S_TAU_P], state[S_TAU_Y]   # reported by this step's sample
        seq_now = steps[0]
        t0, t1, time = _period(fn, m, d, qpos, ctrl, ints, floats, w0, w1, state[S_TIME])
        state[S_UD_P] = w0
        state[S_UD_Y] = w1
        state[S_TIME] = time
        state[S_TAU_P] = t0
        state[S_TAU_Y] = t1
        state[S_SAT] = sat
        steps[0] = seq_now + 1
        if _failed(warn, warn_seen, qvel):
            return UNSTABLE, j
        if quantised:
            g, dt = floats[F_GAIN], floats[F_PERIOD]
            a0, r0 = _report(qpos[ints[I_THETA]], qvel[ints[I_THETA_DOT]], state[S_M0],
                             state[S_M2], floats[F_RES_P], g, dt)
            a1, r1 = _report(qpos[ints[I_PSI]], qvel[ints[I_PSI_DOT]], state[S_M1],
                             state[S_M3], floats[F_RES_Y], g, dt)
            state[S_M0] = a0
            state[S_M1] = a1
            state[S_M2] = r0
            state[S_M3] = r1
        state[S_SENT_P] = w0
        state[S_SENT_Y] = w1
        _put_row(rows, i, t, x0, x1, x2, x3, th, ps, thd, psd, ref, j, u0, u1, w0, w1,
                 tau0, tau1, nan)
        seq[i] = seq_now
        flags[i, 0] = True
        if safe:
            flags[i, 1] = saturated != 0.0
            flags[i, 2] = False
    return DONE, count


if AVAILABLE:
    _report, _clamp, _failed, _period, _inside, _put_row = map(
        _jit, (_report, _clamp, _failed, _period, _inside, _put_row))
    run_chunk = _jit(_run_chunk)
else:  # pragma: no cover
    run_chunk = None
