"""User-facing errors: one line, non-zero exit, no traceback (see ``granular.cli``).

Exit statuses of every command: 0 success, 2 bad input (:class:`UserError`: a value out of
range, a missing, foreign or unwritable file; nothing is written), 3 the run itself failed
(``granular simulate``: a blow-up, a stalled solver, a full disk; the last checkpoint is
kept), 130 / 143 stopped by SIGINT / SIGTERM (``granular simulate`` writes a checkpoint
first; ``--resume`` continues it).
"""

EXIT_USER = 2
EXIT_FAILED = 3
EXIT_SIGNAL = {"SIGINT": 130, "SIGTERM": 143}


class UserError(Exception):
    """Bad input from the user (a parameter out of range, a missing or foreign file).

    The CLI prints ``granular: error: <message>`` on one line and exits with status 2.
    The message must name the bad value and the valid range or form.
    """


def check_range(name: str, value, lo=None, hi=None, lo_open=False, hi_open=False):
    """Raise :class:`UserError` unless ``lo <= value <= hi`` (open ends as flagged).

    A missing bound is infinite and open: infinities and NaN are never in range. Returns
    ``value`` so it can be used inline.
    """
    bad = False
    if value is None or value != value or value in (float("inf"), float("-inf")):
        bad = True
    else:
        if lo is not None and (value < lo or (lo_open and value == lo)):
            bad = True
        if hi is not None and (value > hi or (hi_open and value == hi)):
            bad = True
    if bad:
        left = "(" if (lo_open or lo is None) else "["
        right = ")" if (hi_open or hi is None) else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise UserError(
            f"{name} = {value!r} is out of range; valid range is {left}{lo_s}, {hi_s}{right}"
        )
    return value
