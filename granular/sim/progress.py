"""Live progress of ``granular simulate``, one line every few seconds (like LAMMPS ``thermo``).

:class:`Progress` runs each chunk of the step loop (:meth:`Progress.run`) in sub-chunks
sized to take about :data:`SUBCHUNK_S` seconds of wall time, so a line comes at least every
``every`` seconds even in a dense transient where one chunk of steps takes minutes. The
split does not change the physics: the compiled loop carries its whole state between calls
(positions, velocities, Verlet list, warm-start impulses), so ``run(a); run(b)`` equals
``run(a + b)`` bit for bit; the caller's chunk boundaries (sampling, the equilibrium
thermostat, checkpoints) are untouched.

Each line averages the series rows of the steps since the previous line (columns of
``series.parquet``, see docs/observables.md; the prefix ``granular simulate: `` is cut)::

        step   strain         T       p_s       s_s  sweeps    resid  strain/s      ETA
         470     2.35     1.952     59.13     18.31   176.7  1.0e-04      1.16       1s

``strain`` is the total strain gamma_dot t (time t for unsheared runs, whose rate is then
time per wall second); ``T`` the granular temperature; ``p_s``, ``s_s`` the static-stress
pressure (sigma_xx + sigma_yy)/2 and shear stress -sigma_xy; ``sweeps`` the mean
Gauss-Seidel sweeps per step; ``resid`` the largest solver residual; ETA from the rate of the
last interval. Plain lines only (no carriage returns), so a log file or a cluster's job
output reads the same as a terminal.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from granular.errors import check_range
from granular.sim.engine import SF_RES, SF_S, SF_TEMP, SI_ITER

DEFAULT_EVERY = 10.0  # seconds between progress lines (0: none)
SUBCHUNK_S = 1.0  # longest wall time of one compiled call
# measured cold compile of every kernel of a run (2-core machine, numba 0.6x): 10-40 s
COMPILE_NOTE = "compiling kernels (first run, ~10-40 s; cached afterwards)..."


def kernels_cold() -> bool:
    """Whether the step-loop kernel has neither been compiled in this process nor cached on
    disk (``NUMBA_CACHE_DIR``, keyed on the kernel sources by ``granular/__init__.py``)."""
    from granular.sim.engine import run_steps

    if run_steps.signatures:
        return False
    cache_dir = os.environ.get("NUMBA_CACHE_DIR")
    try:  # numba's own index file of this function's cache
        return not Path(run_steps._cache._cache_file._index_path).exists()
    except AttributeError:
        if not cache_dir:
            return True
        return not any(Path(cache_dir).rglob("engine.run_steps-*.nbi"))


def _fmt_duration(s: float) -> str:
    if not np.isfinite(s):
        return "?"
    s = int(round(s))
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


class Progress:
    """Runs chunks of the step loop and prints a progress line every ``every`` seconds.

    Parameters
    ----------
    params : RunParams
        The run's parameters: ``dt`` and ``shear_rate`` (strain = gamma_dot * step * dt;
        shear_rate 0 reports time instead of strain), read when a line is printed (a scene
        sets its shear rate after loading).
    log : text stream (stderr by default)
    every : float
        Seconds between lines, >= 0; 0 switches the lines off (the sub-chunking stays off
        too, the caller's chunks run whole).
    """

    PREFIX = "granular simulate: "

    def __init__(self, params, log=sys.stderr, every=DEFAULT_EVERY):
        self.every = float(check_range("progress_every", every, 0.0, None))
        self.params = params
        self.log = log
        self._rate = None  # steps per wall second of the last compiled call
        self._last = None  # wall time of the last line
        self._rows_f = []
        self._rows_i = []
        self._header = False
        self._t_start = time.perf_counter()
        self._cold = self.every > 0 and kernels_cold()
        if self._cold:
            self._print(COMPILE_NOTE)

    def _print(self, text: str) -> None:
        print(self.PREFIX + text, file=self.log, flush=True)

    def run(self, eng, length: int, sample_first: bool, nsteps: int):
        """``eng.run(length, sample_first)`` in wall-bounded pieces; same return value.

        ``nsteps`` is the run's last step index (for strain fraction and ETA).
        """
        if self.every <= 0:
            return eng.run(length, sample_first=sample_first)
        if self._last is None:
            self._last = time.perf_counter()
        parts_f, parts_i, smp = [], [], None
        done = 0
        while done < length:
            k = length - done
            if self._rate is not None:
                # end the call near the next line's time (never more than SUBCHUNK_S away)
                left = self._last + self.every - time.perf_counter()
                target = min(SUBCHUNK_S, max(left, 0.02 * self.every))
                k = min(k, max(1, int(self._rate * target)))
            elif done == 0 and length > 1:
                k = 1  # first call: compile (or load) and measure with one step
            t0 = time.perf_counter()
            f, i, s = eng.run(k, sample_first=sample_first and done == 0)
            wall = time.perf_counter() - t0
            if wall > 0:
                self._rate = k / wall
            if done == 0:
                smp = s
            if self._cold:  # the first call compiled: keep it out of the rate and the ETA
                self._cold = False
                self._rate = None
                self._print(f"kernels ready after {time.perf_counter() - self._t_start:.0f} s")
                self._last = time.perf_counter()
                parts_f.append(f)
                parts_i.append(i)
                done += k
                continue
            parts_f.append(f)
            parts_i.append(i)
            self._rows_f.append(f)
            self._rows_i.append(i)
            done += k
            now = time.perf_counter()
            if now - self._last >= self.every:
                self._line(eng.step, nsteps, now - self._last)
                self._last = now
        if len(parts_f) == 1:
            return parts_f[0], parts_i[0], smp
        return np.concatenate(parts_f), np.concatenate(parts_i), smp

    def _line(self, step: int, nsteps: int, wall: float) -> None:
        f = np.concatenate(self._rows_f)
        i = np.concatenate(self._rows_i)
        self._rows_f, self._rows_i = [], []
        gd, dt = float(self.params.shear_rate), float(self.params.dt)
        sheared = gd > 0
        unit = gd * dt if sheared else dt  # strain (or time) per step
        rate = f.shape[0] * unit / wall
        eta = (nsteps - step) * unit / rate if rate > 0 else float("inf")
        if not self._header:
            x = "strain" if sheared else "t"
            self._print(
                f"{'step':>8} {x:>8} {'T':>9} {'p_s':>9} {'s_s':>9} {'sweeps':>7} "
                f"{'resid':>8} {x + '/s':>9} {'ETA':>8}"
            )
            self._header = True
        p_s = 0.5 * (f[:, SF_S] + f[:, SF_S + 1]).mean()
        s_s = -f[:, SF_S + 2].mean()
        self._print(
            f"{step:>8d} {step * unit:>8.4g} {f[:, SF_TEMP].mean():>9.4g} {p_s:>9.4g} "
            f"{s_s:>9.4g} {i[:, SI_ITER].mean():>7.1f} {f[:, SF_RES].max():>8.1e} "
            f"{rate:>9.3g} {_fmt_duration(eta):>8}"
        )


__all__ = ["Progress", "DEFAULT_EVERY", "kernels_cold"]
