"""The core: errors, the typed TOML layer, the caches, the phase checkpoints, small dense
algebra and the one-step integrators. Imports nothing else of reconfsim.

numba's kernel folder is chosen here, before any module of reconfsim compiles or loads a
kernel (every module with kernels is in a package that imports this one first: see
:mod:`.cache` for why the folder is named by the sources)."""

from .cache import use_kernel_cache

use_kernel_cache()
