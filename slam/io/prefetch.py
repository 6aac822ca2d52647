"""Frames decoded ahead, on other threads, while the current one is used."""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace

from slam.core.sequence import Frame, Sequence

PREFETCH_ENV = "SLAMSCOPE_PREFETCH"  # "0": frames_ahead decodes nothing ahead (to compare, or to debug a reader)


def frames_ahead(sequence: Sequence, images: Callable[[int], Iterable[str]], indices: list[int] | None = None,
                 ahead: int = 8, workers: int = 2) -> Iterator[Frame]:
    """The sequence's frames in order (or those of `indices`), with the images that `images(i)` names
    ("rgb", "depth", "instances") already being decoded on `workers` threads up to `ahead` frames
    before frame i is used.

    PNG decoding is most of what a front-end pass spends on a simulated sequence (a noisy 16-bit depth
    PNG takes ~5 ms), and OpenCV releases the GIL while it decodes, so on another core it runs beside
    segmentation. A prefetched image is decoded once (the frame hands out the same array each call).
    An error (a missing or damaged file) is raised where frame i or its image is asked for, as without
    prefetching, never early. Only sequences whose images may be read from several threads in any
    order say so (`concurrent_reads`: TUM folders; an archive's or a bag's readers only move forward);
    the others, and SLAMSCOPE_PREFETCH=0, get the plain lazy frames."""
    order = range(len(sequence)) if indices is None else indices
    n = len(order)
    if workers < 1 or not sequence.concurrent_reads or os.environ.get(PREFETCH_ENV, "1") == "0":
        yield from (sequence.frame(i) for i in order)
        return
    pool = ThreadPoolExecutor(workers, thread_name_prefix="decode")
    pending: deque[Frame | Exception] = deque()

    def submit(i: int) -> None:
        try:
            frame = sequence.frame(i)
        except Exception as e:  # raised when frame i's turn comes
            pending.append(e)
            return
        futures: dict[str, Future] = {name: pool.submit(getattr(frame, name)) for name in images(i)}
        pending.append(replace(frame, **{f"load_{name}": f.result for name, f in futures.items()}))

    try:
        for k in range(min(ahead, n)):
            submit(order[k])
        for k in range(n):
            item = pending.popleft()
            if isinstance(item, Exception):
                raise item
            if k + ahead < n:
                submit(order[k + ahead])
            yield item
    finally:
        # A consumer that stops early (an error, an interrupt) leaves nothing decoding behind it.
        pool.shutdown(wait=True, cancel_futures=True)
