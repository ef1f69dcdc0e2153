"""Progress bars for long loops (tqdm on stderr: rate and ETA)."""

from __future__ import annotations

from typing import Callable


def progress_bar(desc: str, unit: str) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that draws one tqdm bar and closes it when done."""
    from tqdm import tqdm

    bar: dict[str, tqdm] = {}

    def update(done: int, total: int) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, initial=done, desc=desc, unit=unit, dynamic_ncols=True)
        else:
            bar["bar"].update(done - bar["bar"].n)
        if done >= total:
            bar["bar"].close()

    return update
