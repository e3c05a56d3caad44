"""ProxSuite, loaded in its baseline (SSE2) build.

ProxSuite's wheels carry three builds of the same solver (baseline, AVX2, AVX-512) and load the widest the
CPU runs. The AVX builds give answers whose last bits depend on where the heap puts the solver's working
arrays: solving the same small dense QP 24 times in one process, with nothing but the allocations around
it changed, gave two or more different solutions (differing in their last bits) for 15-17 of 30 random
problems, and none with the baseline build, which was also the faster on these sizes (0.061 s against
0.088-0.098 s for the 720 solves). An episode is a long chain of such solves through a contact-rich
simulation, so those bits grow into different episodes: the same episode in two processes gave rewards
of -5836.43 and -5836.85. rrc_opt's force problems are 6-9 variables with at most 24 constraints, where
wide vectors buy nothing.

The build is chosen when ``proxsuite`` is first imported, by ``proxsuite/__init__.py`` asking
``proxsuite.instructionset`` what the CPU has. :func:`load` answers "baseline only" to that one question
(the real ``instructionset`` module is loaded right after); this module calls it when it is imported,
which ``import rrc_opt`` does first.
If ``proxsuite`` was imported before, its build stays (loading a second build into one process aborts it)
and a ``RuntimeWarning`` says that results may then differ between processes in their last bits. Set
``RRC_OPT_PROXSUITE_NATIVE=1`` to keep ProxSuite's own choice.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
import types
import warnings
from typing import Any

logger = logging.getLogger(__name__)

BASELINE = "proxsuite.proxsuite_pywrap"
"""The module name of ProxSuite's baseline build."""

_ISA = "proxsuite.instructionset"


def load() -> Any:
    """The ``proxsuite`` package, importing it with its baseline build unless it is imported already (or
    ``RRC_OPT_PROXSUITE_NATIVE`` is set to a non-empty value other than ``0``)."""
    native = os.environ.get("RRC_OPT_PROXSUITE_NATIVE", "") not in ("", "0")
    if "proxsuite" not in sys.modules and not native:
        fake = types.ModuleType(_ISA)
        fake.has_AVX512F = fake.has_AVX2 = lambda: False  # type: ignore[attr-defined]
        sys.modules[_ISA] = fake
        try:
            import proxsuite
        finally:
            del sys.modules[_ISA]
        importlib.import_module(_ISA)  # the real module, for whoever asks later
    import proxsuite

    build = build_name(proxsuite)
    if build not in (BASELINE, "unknown"):
        message = (f"ProxSuite runs its {build} build: force solutions, and with them episodes, may differ "
                   "between processes in their last bits")
        if native:
            logger.info("%s (RRC_OPT_PROXSUITE_NATIVE is set)", message)
        else:
            warnings.warn(f"{message} (proxsuite was imported before rrc_opt)", RuntimeWarning, stacklevel=2)
    return proxsuite


def build_name(proxsuite: Any) -> str:
    """The module name of the ProxSuite build that ``proxsuite`` runs (for example
    ``"proxsuite.proxsuite_pywrap_avx2"``), or ``"unknown"`` for a package without several builds."""
    sub = getattr(proxsuite, "_submodule", None)
    return getattr(sub, "__name__", "unknown")


load()
