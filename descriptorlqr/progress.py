"""Progress of long operations: a bar where someone is watching, ``logging`` lines always.

Every long operation (``von_karman`` on levels ≥ 2, ``lqr``, ``lqe``, ``simulate``) reports
through one :class:`Progress`:

- a `tqdm <https://tqdm.github.io>`_ bar on standard error when it is a terminal or the code runs
  in a Jupyter kernel (a widget if ``ipywidgets`` is installed, else text), or when asked for
  with ``progress=True``; ``progress=False`` (or tqdm's own ``TQDM_DISABLE=1``) turns it off;
- a line per step to the ``logging`` logger of the reporting module, at level INFO, shown by
  whatever logging set-up the application has (the package adds only a ``NullHandler``, so an
  unconfigured program prints nothing); while a bar is shown these lines are written above it
  (``tqdm.contrib.logging``), not through it;
- ``verbose=True`` prints the step lines to standard output *instead of* the bar.

tqdm rather than rich: it is one small pure-Python package with no dependencies that imports
quickly (``docs/benchmarks.md``, import time), draws in terminals and notebooks alike, and
rate-limits its own redraws, so a solver may update it every step.
"""

from __future__ import annotations

import contextlib
import logging
import math
import sys

__all__ = ["Progress", "watched", "residual_digits"]


def watched() -> bool:
    """Whether someone is watching: standard error is a terminal, or this is a Jupyter kernel.

    Example
    -------
    >>> watched() in (True, False)
    True
    """
    return bool(getattr(sys.stderr, "isatty", lambda: False)()) or _in_jupyter_kernel()


def _in_jupyter_kernel() -> bool:
    shell = getattr(sys.modules.get("IPython"), "get_ipython", lambda: None)()
    return type(shell).__name__ == "ZMQInteractiveShell"


def residual_digits(residual: float) -> float:
    """Decimal digits a relative residual has gained from 1 (the bar position of the solvers), ``≥ 0``.

    Example
    -------
    >>> residual_digits(1e-6)
    6.0
    """
    return max(0.0, -math.log10(residual)) if residual > 0 else math.inf


def _bar_class():
    if _in_jupyter_kernel():
        try:
            import ipywidgets  # noqa: F401  (tqdm.notebook draws with it)
            from tqdm.notebook import tqdm
            return tqdm
        except ImportError:
            pass
    from tqdm import tqdm
    return tqdm


class Progress:
    """One long operation's progress: a bar (if shown), log lines, printed lines (if ``verbose``).

    Parameters
    ----------
    desc : str
        What runs (the bar's label), e.g. ``'RADI'``.
    total : float
        Position of the finished operation (steps, or residual digits for the solvers).
    logger : logging.Logger
        Where the step lines go (at INFO).
    show : bool, optional
        Draw a bar: ``None`` (default) when :func:`watched`, ``True`` always, ``False`` never.
    verbose : bool
        Print the step lines to standard output; no bar then (nothing is shown twice).
    unit : str
        Unit of ``total`` in the bar: ``'step'`` or ``'row'`` (counted), or a unit of a fractional
        position such as ``'digit'`` or ``'phase'`` (shown with one decimal).

    Example
    -------
    >>> import logging
    >>> with Progress("demo", 3, logger=logging.getLogger("demo"), show=False) as report:
    ...     for i in range(3):
    ...         report.update(i + 1)
    ...     report.line("done")
    """

    def __init__(self, desc: str, total: float, *, logger: logging.Logger, show: bool | None = None,
                 verbose: bool = False, unit: str = "step"):
        self.desc, self.logger, self.verbose = desc, logger, verbose
        self.bar = None
        self._redirect = contextlib.ExitStack()
        if not verbose and (watched() if show is None else show):
            from tqdm.contrib.logging import logging_redirect_tqdm

            bar_class = _bar_class()
            self._redirect.enter_context(logging_redirect_tqdm(tqdm_class=bar_class))
            fmt = "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} " + unit + "s [{elapsed}<{remaining}{postfix}]"
            self.bar = bar_class(total=total, desc=desc, file=sys.stderr, leave=True, dynamic_ncols=True,
                                 bar_format=None if unit in ("step", "row") else fmt, unit=unit)

    def phase(self, name: str) -> None:
        """Label the bar with the phase that runs now (e.g. ``'K0'``, ``'certificate'``)."""
        if self.bar is not None:
            self.bar.set_description_str(f"{self.desc} · {name}")

    def update(self, position: float, **postfix) -> None:
        """Move the bar to ``position`` (clipped to ``[0, total]``) and show ``postfix`` beside it."""
        if self.bar is None:
            return
        position = min(max(position, 0.0), self.bar.total)
        if postfix:
            self.bar.set_postfix(postfix, refresh=False)
        self.bar.update(position - self.bar.n)

    def line(self, message: str) -> None:
        """One step's line: to the logger at INFO, and printed if ``verbose``."""
        self.logger.info(message)
        if self.verbose:
            print(message, flush=True)

    def close(self) -> None:
        """Remove the bar's redirection of logging; the finished bar stays on screen."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self._redirect.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
