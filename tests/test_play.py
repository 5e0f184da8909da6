"""Tests of play.py: a checkpoint's replay reproduces its eval.jsonl line and never modifies the run folder, the MP4
has the documented frame count (play.video_frame_count), record_video() leaves the random generators alone, bad input
is one line with exit status 2 and nothing written, the stills of docs/tasks.md, and the MJCF cameras change no
physics. The rendering tests skip, with the backend's error, where no OpenGL backend works."""

import glob
import hashlib
import json
import os
import re
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import torch
from tiny import tiny_run_flags

import play
import ppo_stabilize as ps
from stabilize_utils import ASSETS, video
from stabilize_utils.cli import parse_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--task", "cartpole", *tiny_run_flags()]


def run_script(script, *args, cwd):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, script), *map(str, args)], cwd=cwd, capture_output=True, text=True
    )


def skip_without_gl(proc):
    """A replay that could not render exits 1 with play.gl_problem()'s line: skip with it."""
    if proc.returncode == 1 and "no OpenGL backend" in proc.stderr:
        pytest.skip(proc.stderr.strip())


def folder_digest(folder):
    """relative path -> sha256 of every file under folder (hidden ones included)."""
    digest = {}
    for parent, _, names in os.walk(folder):
        for name in names:
            path = os.path.join(parent, name)
            with open(path, "rb") as f:
                digest[os.path.relpath(path, folder)] = hashlib.sha256(f.read()).hexdigest()
    return digest


def printed_line(stdout, prefix):
    lines = [line for line in stdout.splitlines() if line.startswith(prefix)]
    assert len(lines) == 1, stdout
    return json.loads(lines[0][len(prefix) :])


def printed_eval(stdout):
    return printed_line(stdout, "eval: ")


def recorded(run_dir, iteration):
    with open(os.path.join(run_dir, "eval.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    return [row for row in rows if row["iteration"] == iteration][-1]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("tiny")
    proc = run_script("ppo_stabilize.py", *TINY, "--runs-dir", tmp / "runs", cwd=tmp)
    assert proc.returncode == 0, proc.stderr
    (run_dir,) = glob.glob(str(tmp / "runs" / "*"))
    return run_dir


def test_replay_reproduces_eval_jsonl_without_video(tiny_run, tmp_path):
    """A checkpoint file (the last one): the printed evaluation is its eval.jsonl line, exactly; nothing rendered."""
    before = folder_digest(tiny_run)
    proc = run_script("play.py", os.path.join(tiny_run, "checkpoints", "model_1.pt"), "--no-video", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    metrics = printed_eval(proc.stdout)
    assert metrics["iteration"] == 1
    assert metrics == recorded(tiny_run, 1)
    assert "eval.jsonl, iteration 1: identical" in proc.stdout
    # Table 4's conditions of the same trajectories: each holds at least as often as C, their conjunction
    conditions = printed_line(proc.stdout, "conditions: ")
    assert list(conditions) == ["angles", "speeds"]
    assert all(metrics["occupancy"] <= share <= 1.0 for share in conditions.values())
    assert folder_digest(tiny_run) == before
    assert os.listdir(tmp_path) == []


def test_condition_names_are_the_keys_of_every_tasks_conditions():
    expected = dict(
        acrobot=("angles", "speeds"),
        pendubot=("angles", "speeds"),
        cartpole=("angles", "speeds"),
        double_cartpole=("angles", "speeds"),
        quadcopter=("position", "speed", "spin", "tilt"),
        franka=("P_pR", "P_v"),
        humanoid=("position", "speed", "spin"),
    )
    for name, task in ps.TASKS.items():
        qpos, qvel, goal = ps.start_bank(task, 2)
        env = ps.StabilizeVecEnv(task, 2, sim_threads=1)
        env.reset_to(qpos, qvel, goal)
        s = env.physics_state()
        assert play.condition_names(task) == tuple(task.conditions(s, task.features(s))) == expected[name], name
        env.close()


def test_replay_writes_video_of_documented_length(tiny_run, tmp_path):
    """A run folder: best.pt, its eval.jsonl line, an MP4 of video_frame_count frames, the run folder unchanged."""
    import imageio.v2 as imageio

    before = folder_digest(tiny_run)
    out = tmp_path / "v.mp4"
    proc = run_script("play.py", tiny_run, "--num-starts", 1, "--width", 64, "--height", 48, "--out", out, cwd=tmp_path)
    skip_without_gl(proc)
    assert proc.returncode == 0, proc.stderr
    best_iteration = torch.load(os.path.join(tiny_run, "checkpoints", "best.pt"), weights_only=False)["iteration"]
    metrics = printed_eval(proc.stdout)
    assert metrics["iteration"] == best_iteration
    assert metrics == recorded(tiny_run, best_iteration)
    expected = play.video_frame_count(ps.TASKS["cartpole"], 1)
    assert expected == 1 * 600 // 2  # 600 steps at 60 Hz, one frame every 2nd step: 30 frames/s
    with imageio.get_reader(str(out)) as reader:
        assert reader.count_frames() == expected
        assert reader.get_meta_data()["fps"] == 30.0
        assert reader.get_data(0).shape == (48, 64, 3)
    assert f"({expected} frames, 30 frames/s)" in proc.stdout
    assert folder_digest(tiny_run) == before
    assert sorted(os.listdir(tmp_path)) == ["v.mp4"]  # no temporary file left, no videos/ folder


def test_record_video_and_stills(tiny_run, tmp_path):
    """record_video() on the run's agent returns the documented count, writes that many frames and leaves torch's and
    numpy's global generators alone; write_stills() writes one PNG per task at the requested size."""
    script = f"""
import json, sys
import numpy as np, torch
import play
problem = play.gl_problem()
if problem:
    print(json.dumps(dict(skip=problem)))
    sys.exit(0)
run_dir, cfg, ckpt = play.load_run({tiny_run!r})
agent = play.make_agent(cfg, ckpt)
torch_state, np_state = torch.get_rng_state(), np.random.get_state()
count = play.record_video(cfg, agent, {str(tmp_path / "r.mp4")!r}, num_starts=1, width=32, height=24)
np_after = np.random.get_state()
rng_kept = bool(torch.equal(torch_state, torch.get_rng_state()))
rng_kept &= bool(np.array_equal(np_state[1], np_after[1])) and np_state[2:] == np_after[2:]
stills = play.write_stills({str(tmp_path / "stills")!r}, 32, 24)
print(json.dumps(dict(count=count, rng_kept=rng_kept, stills=stills, training=agent.training)))
"""
    proc = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[-1])
    if "skip" in result:
        pytest.skip(result["skip"])
    import imageio.v2 as imageio

    assert result["count"] == play.video_frame_count(ps.TASKS["cartpole"], 1) == 300
    with imageio.get_reader(str(tmp_path / "r.mp4")) as reader:
        assert reader.count_frames() == result["count"]
    assert result["rng_kept"] and not result["training"]
    assert [os.path.basename(p) for p in result["stills"]] == [f"{t}.png" for t in ps.TASKS]
    for path in result["stills"]:
        assert imageio.imread(path).shape == (24, 32, 3)


def test_missing_run_folder_is_one_line_exit_2(tmp_path):
    proc = run_script("play.py", tmp_path / "no-such-run", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and proc.stderr.startswith("error: "), proc.stderr
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "argv, message",
    [
        (["{run}", "--num-starts", "0"], "--num-starts must be >= 1"),
        (["{run}", "--num-starts", "5"], "the run's bank has 4 states"),
        (["{run}", "--width", "33"], "--width must be an even number"),
        (["{run}", "--out", "{run}/v.mp4"], "inside the run folder"),
        (["{run}", "--out", "v.avi"], "must be an .mp4 file"),
        (["{run}", "--no-video", "--out", "v.mp4"], "--no-video"),
        (["{run}", "--stills", "img"], "not both"),
        ([], "give a run folder"),
        (["{run}/config.json"], "no config.json in"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tiny_run, tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    before = folder_digest(tiny_run)
    assert play.main([a.format(run=tiny_run) for a in argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("error: ") and len(captured.err.strip().splitlines()) == 1, captured.err
    assert message in captured.err
    assert os.listdir(tmp_path) == []
    assert folder_digest(tiny_run) == before


def test_bad_value_is_tyro_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        play.main(["x", "--width", "wide"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err


def test_stills_in_docs():
    """docs/tasks.md shows docs/img/<task>.png (python play.py --stills docs/img) for every task."""
    with open(os.path.join(ROOT, "docs", "tasks.md")) as f:
        text = f.read()
    for name in ps.TASKS:
        assert os.path.isfile(os.path.join(ROOT, "docs", "img", f"{name}.png")), name
        assert f"(img/{name}.png)" in text, name
    assert "python play.py --stills docs/img" in text


# the camera element every MJCF has for play.py; removing it must give back the model without it
CAMERA_ELEMENT = re.compile(r"<camera\b[^>]*/>")
CAMERA_FIELDS = re.compile(r"^(cam_|name|nnames|ncam$|nbuffer$|signature$)")  # what a camera (and its name) changes


@pytest.mark.parametrize("task", list(ps.TASKS))
def test_camera_changes_no_physics(task):
    """The MJCF with its camera and without it: every model field but the camera's and the name tables' is equal,
    and 100 steps from the bank's first state under the same random controls give bit-equal qpos and qvel."""
    with open(os.path.join(ASSETS, ps.TASKS[task].xml)) as f:
        text = f.read()
    without, found = CAMERA_ELEMENT.subn("", text)
    assert found == 1
    with_cam, no_cam = mujoco.MjModel.from_xml_string(text), mujoco.MjModel.from_xml_string(without)
    assert with_cam.ncam == 1 and no_cam.ncam == 0 and with_cam.camera(play.CAMERA).id == 0
    for owner_a, owner_b in ((with_cam, no_cam), (with_cam.opt, no_cam.opt), (with_cam.stat, no_cam.stat)):
        for name in dir(owner_a):
            if name.startswith("_") or CAMERA_FIELDS.match(name):
                continue
            a, b = getattr(owner_a, name), getattr(owner_b, name)
            if isinstance(a, np.ndarray):
                assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name
            elif isinstance(a, (int, float)):
                assert a == b, name
    qpos, qvel, _ = ps.start_bank(ps.TASKS[task], ps.TASKS[task].eval_bank_size)
    datas = [mujoco.MjData(m) for m in (with_cam, no_cam)]
    for d in datas:
        d.qpos[:], d.qvel[:] = qpos[0], qvel[0]
    lo, hi = with_cam.actuator_ctrlrange.T
    rng = np.random.default_rng(0)
    for _ in range(100):
        ctrl = rng.uniform(lo, hi)
        for m, d in zip((with_cam, no_cam), datas):
            d.ctrl[:] = ctrl
            mujoco.mj_step(m, d)
    assert np.array_equal(datas[0].qpos, datas[1].qpos) and np.array_equal(datas[0].qvel, datas[1].qvel)
    assert np.isfinite(datas[0].qpos).all()


def test_capture_video_writes_final_and_best_videos_and_tensorboard_images(tmp_path, monkeypatch):
    probe = subprocess.run(  # in a subprocess: OpenGL must be chosen before mujoco is imported
        [
            sys.executable,
            "-c",
            "import play; print(play.gl_problem())",
        ],
        capture_output=True,
        text=True,
    )
    if probe.stdout.strip() != "None":
        pytest.skip(probe.stdout.strip() or probe.stderr.strip())
    monkeypatch.setattr(video, "VIDEO_STARTS", 1)
    monkeypatch.setattr(video, "VIDEO_SIZE", (64, 48))
    runs = str(tmp_path / "runs")
    argv = [*TINY, "--runs-dir", runs]
    rendered, render = [], video.render_video
    monkeypatch.setattr(video, "render_video", lambda *a: rendered.append(a[2]) or render(*a))
    assert ps.main([*argv, "--capture-video"]) == 0
    (name,) = os.listdir(runs)
    videos = sorted(os.listdir(os.path.join(runs, name, "videos")))
    best_it = json.load(open(os.path.join(runs, name, "summary.json")))["best"]["iteration"]
    assert videos == sorted({"final_it1.mp4", f"best_it{best_it}.mp4"})
    assert rendered == (["final"] if best_it == 1 else ["final", "best"])  # one checkpoint is rendered once
    import imageio.v3 as iio

    frames = iio.imread(os.path.join(runs, name, "videos", "final_it1.mp4"))
    assert frames.shape == (play.video_frame_count(ps.TASKS["cartpole"], 1), 48, 64, 3)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(os.path.join(runs, name)).Reload()
    assert {"video/final", "video/best"} <= set(events.Tags()["images"])
    # the flag is runtime-only: the run's config and name are those of the same run without it
    assert name == ps.default_run_name(ps.resolve_config(parse_cli(ps.Args, argv)))


def test_an_out_where_no_file_can_be_made_is_one_line_before_the_evaluation(capsys):
    if not os.path.isdir("/proc"):
        pytest.skip("no /proc")
    run = os.path.join(ROOT, "results", "long", "pendubot__beta1__cap4__full__cpu-long__s0__b4294dfc")
    assert play.main([run, "--out", "/proc/x.mp4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: --out /proc/x.mp4: it is not writable"]
