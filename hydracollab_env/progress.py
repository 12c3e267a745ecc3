"""Progress bars (tqdm) that the caller can turn off and the user can turn off everywhere.

Every bar of the project is :func:`progress_bar`: off where the caller passes ``progress=False``, and
off wherever ``TQDM_DISABLE`` is set (1 / true / yes / on) when the bar is made. tqdm reads its
``TQDM_*`` variables once, at import, and a caller's ``disable=`` overrides them; this reads
``TQDM_DISABLE`` at each bar, so a script's ``--no-progress`` (which sets it) works after the import.
"""

from __future__ import annotations

import os

ON = ("1", "true", "yes", "on")


def progress_off() -> bool:
    """Whether ``TQDM_DISABLE`` turns every bar off now."""
    return os.environ.get("TQDM_DISABLE", "").strip().lower() in ON


def progress_bar(iterable=None, *, progress: bool = True, **kwargs):
    """``tqdm.auto.tqdm(iterable, **kwargs)``, disabled where not `progress` or under TQDM_DISABLE."""
    from tqdm.auto import tqdm

    if not progress or progress_off():
        kwargs["disable"] = True
    return tqdm(iterable, **kwargs)
