"""numba, with emcsim's cache folder configured: the kernel modules import it from here.

numba picks a kernel's cache folder when the kernel is decorated, so the folder must be set
before the first ``@nb.njit(cache=True)``. Every module that defines kernels imports
``nb`` from this module; importing :mod:`emcsim` itself, the configuration, the store or
the sweep driver loads no numba at all (about 90 MB a process, and 50 MB more once a
kernel runs), so a sweep's driver stays small (:func:`emcsim.experiments.sweep.run_sweep`).
"""

from __future__ import annotations

import numba as nb
from numba.core.options import DefaultOptions

from emcsim._numba_cache import configure_cache

__all__ = ["NO_REFCOUNTS", "nb"]

#: ``nb.njit(**NO_REFCOUNTS)`` compiles a kernel without NRT reference counts (numba's
#: ``_nrt`` target option; nothing where a numba lacks it, with the same results): an
#: atomic instruction for each array a call binds or passes on, which the hot kernels of
#: :mod:`emcsim.control.argmin` paid per server and per sample. Such a kernel must not
#: allocate, return or keep an array (numba refuses the first two when it compiles); its
#: callers keep the arrays alive (docs/design.md, "Speed").
NO_REFCOUNTS: dict[str, bool] = {"_nrt": False} if hasattr(DefaultOptions, "_nrt") else {}

configure_cache()  # once a process: before any kernel below an import of this module
