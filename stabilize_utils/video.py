"""--capture-video: play.py renders checkpoints in its own process; a filmstrip of each video goes to TensorBoard."""

import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

PLAY = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "play.py")

VIDEO_STARTS, VIDEO_SIZE = 4, (320, 240)  # --capture-video: bank states per video, frame width and height


def render_video(ckpt_path: str, path: str, label: str) -> bool:
    """play.py renders one checkpoint into a temporary file, then moved to `path`; False (and one line) if not."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "video.mp4")
        cmd = [
            sys.executable,
            PLAY,
            ckpt_path,
            "--num-starts",
            str(VIDEO_STARTS),
            "--width",
            str(VIDEO_SIZE[0]),
            "--height",
            str(VIDEO_SIZE[1]),
            "--out",
            out,
        ]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0 or not os.path.exists(out):
            reason = (done.stderr.strip().splitlines() or ["no output"])[-1]
            print(f"--capture-video: no {label} video ({reason})", file=sys.stderr)
            return False
        shutil.move(out, path)
    return True


def capture_videos(run_dir: str, writer, final_iteration: int, best_iteration: int):
    """--capture-video: play.py renders the final and the best checkpoint in its own process (it sets up headless
    OpenGL before importing mujoco, which this process has imported already) into a temporary file, which is then
    moved into <run>/videos/; a filmstrip of 8 frames of each goes to TensorBoard. A failure (e.g. no OpenGL) is
    reported in one line and leaves the finished run as it is. When best and final are one checkpoint, it is rendered
    once."""
    final = (os.path.join(run_dir, "checkpoints", f"model_{final_iteration}.pt"), final_iteration)
    best = (os.path.join(run_dir, "checkpoints", "best.pt"), best_iteration)
    os.makedirs(os.path.join(run_dir, "videos"), exist_ok=True)
    for label, (ckpt_path, it) in (("final", final), ("best", best)):
        if not os.path.exists(ckpt_path):
            continue
        path = os.path.join(run_dir, "videos", f"{label}_it{it}.mp4")
        rendered = os.path.join(run_dir, "videos", f"final_it{final_iteration}.mp4")
        if label == "best" and it == final_iteration and os.path.exists(rendered):  # the same checkpoint: once
            shutil.copy2(rendered, path)
        elif not render_video(ckpt_path, path, label):
            continue
        import imageio.v3 as iio

        frames = iio.imread(path)  # (frames, H, W, 3) uint8
        strip = np.concatenate(list(frames[np.linspace(0, len(frames) - 1, 8).astype(int)]), axis=1)
        writer.add_image(f"video/{label}", strip, it, dataformats="HWC")
        print(f"--capture-video: {path} ({len(frames)} frames)")
