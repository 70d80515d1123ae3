"""The inputs of a measuring pass, prepared ahead of the model by worker threads.

A pass measures several cards of one run on one walk over the samples
(measure/passes.py). This module yields, in a fixed order (chunk-major, then card),
what each card's model sees for each chunk of ``batch_size`` samples: the
chunk's samples are loaded and resized **once** and shared by every card of
the pass, and each corruption card's images are corrupted, while the model
works on earlier chunks. Only a bounded window of prepared items exists at a
time, so memory does not grow with the number of samples.

Worker *threads*, not processes: the expensive steps (PIL's LANCZOS resize
and JPEG coding, OpenCV filters, NumPy array arithmetic, the numba kernels
compiled with ``nogil=True``) release the GIL, so threads overlap with the
model's torch work on other cores, share the loaded samples without pickling
or copying, and cost nothing to start. Results do not depend on the number of
workers or on timing: every corruption draw comes from its sample's own
generator (measure.sample_rng) and items are handed over in submission order.

``workers=0`` prepares every item inline when it is asked for: the
sequential path, which the pipelined one must match byte for byte.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field


@dataclass
class StageClock:
    """Seconds spent in each stage, summed over threads (busy time, not wall)."""

    seconds: dict = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, stage: str, dt: float) -> None:
        with self._lock:
            self.seconds[stage] = self.seconds.get(stage, 0.0) + dt

    def timed(self, stage: str, fn: Callable, *args):
        t = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.add(stage, time.perf_counter() - t)


class _Chunks:
    """Each chunk loaded once, by whichever thread asks first; the others wait for it."""

    def __init__(self, load: Callable[[int], object], clock: StageClock):
        self._load, self._clock = load, clock
        self._lock = threading.Lock()
        self._entries: dict[int, list] = {}  # chunk -> [lock, value]

    def get(self, k: int):
        with self._lock:
            entry = self._entries.setdefault(k, [threading.Lock(), None])
        with entry[0]:
            if entry[1] is None:
                entry[1] = self._clock.timed("load", self._load, k)
            return entry[1]

    def drop(self, k: int) -> None:
        with self._lock:
            self._entries.pop(k, None)


@dataclass
class Item:
    chunk: int  # position of the chunk in the pass
    card: int  # position of the card in the pass
    batches: list  # the chunk's measure.Batch objects (shared by all cards)
    inputs: list  # per batch, what prepare_card returned for this card


def prepared(n_chunks: int, n_cards: int, load_chunk: Callable[[int], list],
             prepare_card: Callable[[int, list], list], *, workers: int = 1, window: int | None = None,
             clock: StageClock | None = None, first_chunk: int = 0) -> Iterator[Item]:
    """Items for every (chunk, card), chunk-major. ``load_chunk(k)`` returns
    the chunk's batches; ``prepare_card(card, batches)`` one input per batch
    (it must be thread-safe and not depend on call order). With ``workers``
    >= 1, that many threads prepare items ahead; at most ``window`` items
    (default 2 per worker + 1) exist at a time, the one being consumed
    included. ``first_chunk``: resume there (the chunks before it were measured)."""
    clock = clock or StageClock()
    chunks = _Chunks(load_chunk, clock)
    order = [(k, c) for k in range(first_chunk, n_chunks) for c in range(n_cards)]

    def make(k: int, c: int) -> Item:
        batches = chunks.get(k)
        return Item(k, c, batches, prepare_card(c, batches))

    if workers <= 0:
        for k, c in order:
            yield make(k, c)
            if c == n_cards - 1:
                chunks.drop(k)
        return
    window = 2 * workers + 1 if window is None else max(1, int(window))
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="rbsfm-prepare")
    pending: deque[tuple[int, int, Future]] = deque()
    todo = iter(order)
    try:
        for k, c in todo:
            pending.append((k, c, pool.submit(make, k, c)))
            if len(pending) >= window:
                break
        while pending:
            k, c, fut = pending.popleft()
            item = fut.result()  # in submission order; an error in a worker surfaces here
            if c == n_cards - 1:
                chunks.drop(k)
            yield item
            del item
            nxt = next(todo, None)
            if nxt is not None:
                pending.append((*nxt, pool.submit(make, *nxt)))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def chunk_bounds(n: int, batch_size: int) -> Sequence[tuple[int, int]]:
    """[start, stop) of each chunk of ``batch_size`` samples."""
    return [(s, min(s + batch_size, n)) for s in range(0, n, batch_size)]
