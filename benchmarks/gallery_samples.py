"""Sample figures for the README gallery without a trained run: random-policy GIFs of CartPole
and Acrobot (plus one PNG frame of each) and the clip-objective figure.

    python benchmarks/gallery_samples.py [OUT_DIR]    (default: results/gallery)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402

import rljax  # noqa: E402
from rljax.tools import plotting
from rljax.tools import render  # noqa: E402


def main() -> None:
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "results/gallery")
    for env_id, fps in (("CartPole-v1", 50), ("Acrobot-v1", 15)):
        env, _ = rljax.make(env_id)
        start = time.perf_counter()
        act = render.random_act(env.num_actions)
        frames = render.rollout_frames(jax.random.key(0), env_id, act, None)
        drawn = time.perf_counter()
        name = env_id.split("-")[0].lower()
        gif = render.save_gif(frames, out / f"{name}_random.gif", fps=fps)
        saved = time.perf_counter()
        render.save_frame(frames[len(frames) // 2], out / f"{name}_random_frame.png")
        print(
            f"{env_id}: {len(frames)} frames, rollout+draw {drawn - start:.2f} s, "
            f"gif {saved - drawn:.2f} s, {gif.stat().st_size / 1024:.0f} KiB -> {gif}"
        )
    print("clip objective ->", plotting.clip_objective_figure(out / "clip.png", epsilon=0.2))


if __name__ == "__main__":
    main()
