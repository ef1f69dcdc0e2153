"""Progress bars for long loops (tqdm on stderr: rate and ETA)."""

from __future__ import annotations


class progress_bar:  # noqa: N801 - used like a function: progress_bar("train", "batch")
    """A ``progress(done, total, postfix=None)`` callback drawing one tqdm bar; it closes when
    done reaches total, or on :meth:`close` (e.g. after early stopping)."""

    def __init__(self, desc: str, unit: str):
        self.desc, self.unit = desc, unit
        self.bar = None

    def __call__(self, done: int, total: int, postfix: dict | None = None) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(total=total, initial=done, desc=self.desc, unit=self.unit, dynamic_ncols=True)
        else:
            self.bar.update(done - self.bar.n)
        if postfix:
            self.bar.set_postfix(postfix, refresh=False)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
