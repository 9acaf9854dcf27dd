"""numba, with emcsim's cache folder configured: the kernel modules import it from here.

numba picks a kernel's cache folder when the kernel is decorated, so the folder must be set
before the first ``@nb.njit(cache=True)``. Every module that defines kernels imports
``nb`` from this module; importing :mod:`emcsim` itself, the configuration, the store or
the sweep driver loads no numba at all (about 90 MB a process, and 50 MB more once a
kernel runs), so a sweep's driver stays small (:func:`emcsim.experiments.sweep.run_sweep`).
"""

from __future__ import annotations

import numba as nb

from emcsim._numba_cache import configure_cache

__all__ = ["nb"]

configure_cache()  # once a process: before any kernel below an import of this module
