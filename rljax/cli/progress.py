"""The progress display of `rljax train` and `rljax resume`: a compiling phase, then a bar.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any, Callable


class Progress:
    """What `rljax train` shows while it works: a compiling phase, then the run.

    Steps are counted over all seeds together (aggregate), as in the summary line, and the rate
    clock starts when the program starts running, so the last rate shown is the summary's. On a
    terminal: a tqdm bar; otherwise (CI logs, pipes) a plain line about every 10%.
    """

    def __init__(self, total_steps: int, num_seeds: int, start_steps: int = 0,
                 stream: Any = None, tty: bool | None = None, refresh_s: float = 0.25):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.total = total_steps
        self.num_seeds = num_seeds
        self.steps = start_steps
        self.start_steps = start_steps
        self.refresh_s = refresh_s
        self.bar = None
        self.rate = 0.0
        self.next_line = 0.1 * (1 + int(10 * start_steps / max(total_steps, 1)))
        self.episode_return = float("nan")

    def _print(self, text: str, end: str = "\n") -> None:
        self.stream.write(text + end)
        self.stream.flush()

    def compiling(self, compile_call: Callable[[], Any]) -> tuple[Any, float, bool]:
        """Run `compile_call()` showing its elapsed time; returns (result, seconds, cached)."""
        import jax

        hits = []
        listener = lambda name, **_: hits.append(name) if name.endswith("cache_hits") else None  # noqa: E731
        jax.monitoring.register_event_listener(listener)
        done = threading.Event()
        start = time.perf_counter()
        if self.tty:
            def tick():
                while not done.wait(self.refresh_s):
                    self._print(f"\rcompiling... {time.perf_counter() - start:.1f} s", end="")
            thread = threading.Thread(target=tick, daemon=True)
            thread.start()
        else:
            self._print("compiling...")
        try:
            result = compile_call()
        finally:
            done.set()
            jax.monitoring.unregister_event_listener(listener)
        seconds = time.perf_counter() - start
        cached = bool(hits)
        word = "loaded from the compilation cache" if cached else "compiled"
        self._print(("\r" if self.tty else "") + f"{word} in {seconds:.1f} s" + " " * 10)
        return result, seconds, cached

    def start(self) -> None:
        """The program is compiled and starts running."""
        if self.tty and self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, initial=self.steps, file=self.stream, dynamic_ncols=True,
                            unit="step", unit_scale=True, mininterval=self.refresh_s,
                            bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} env steps "
                                       "(all seeds) [{elapsed}<{remaining}{postfix}]")

    def update(self, steps: int, episode_return: float, run_seconds: float) -> None:
        """All seeds together have taken `steps` env steps in `run_seconds` of running
        (compilation and checkpoints excluded: the summary line's clock); their mean return."""
        self.steps = steps
        self.episode_return = episode_return
        self.rate = (steps - self.start_steps) / max(run_seconds, 1e-9)
        postfix = f"{self.rate:,.0f} steps/s, return {episode_return:.1f}"
        if self.bar is not None:
            self.bar.n = min(steps, self.total)
            self.bar.set_postfix_str(postfix, refresh=False)
            self.bar.refresh()
        elif not self.tty:
            while self.next_line <= 1.0 + 1e-9 and steps >= self.next_line * self.total - 1e-6:
                self._print(f"{100 * self.next_line:3.0f}% {steps:,}/{self.total:,} env steps "
                            f"(all {self.num_seeds} seeds), {postfix}")
                self.next_line += 0.1

    def close(self) -> None:
        """Close the bar (a no-op without one)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
