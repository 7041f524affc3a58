"""Progress bars of the simulators: one tqdm bar per stage ("ray casting", "writing", ...), on stderr."""

from __future__ import annotations

import sys
from collections.abc import Callable

from tqdm import tqdm


def stage_progress() -> Callable[[str, int, int], None]:
    """A `progress(stage, done, total)` callback: a bar per stage, in messages when writing, else in scans."""
    bars: dict[str, tqdm] = {}

    def progress(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(
                total=total, desc=stage, unit="msg" if stage == "writing" else "scan", file=sys.stderr
            )
        bar.update(done - bar.n)
        if done >= total:
            bar.close()

    return progress
