"""Where numba caches the compiled kernels (``cache=True``).

Its default is ``__pycache__`` beside the sources, then a user-wide folder; where
neither can be written (a read-only install, a home folder that is not one), numba
refuses to define a cached function and importing the package fails. :func:`configure`
runs before any kernel is defined: if the package's own ``__pycache__`` is not
writable and ``NUMBA_CACHE_DIR`` is not set, the kernels are cached under
``$HYDRACOLLAB_CACHE/numba`` (or the temp folder), with one warning.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path


def writable(folder: Path) -> bool:
    """The folder exists or can be made, and a file can be created in it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False


def configure(package_dir: Path) -> Path | None:
    """Point numba's cache at a writable folder when the one beside `package_dir`'s sources is not;
    returns the folder chosen, or None where numba's default works (or the user set one)."""
    import numba

    if os.environ.get("NUMBA_CACHE_DIR") or writable(package_dir / "__pycache__"):
        return None
    places = [Path(p) / "numba" for p in (os.environ.get("HYDRACOLLAB_CACHE"),) if p]
    places.append(Path(tempfile.gettempdir()) / f"hydracollab-numba-{os.getuid() if hasattr(os, 'getuid') else 0}")
    for place in places:
        if writable(place):
            numba.config.CACHE_DIR = str(place)
            warnings.warn(
                f"hydracollab_env: {package_dir / '__pycache__'} is not writable; numba caches the compiled "
                f"kernels in {place} (set NUMBA_CACHE_DIR to choose)",
                stacklevel=3,
            )
            return place
    warnings.warn("hydracollab_env: no writable folder for numba's cache; set NUMBA_CACHE_DIR", stacklevel=3)
    return None
