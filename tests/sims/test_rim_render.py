from __future__ import annotations

import numpy as np
import pytest

from sims import render
from sims.rim import RimCell

ACTION = (0.08, 0.07, 0.06)


@pytest.fixture(scope="module")
def recorded():
    cell = RimCell(seed=0)
    draw = cell.draw(np.random.default_rng(1))
    outcome, trace = cell.run(0.1, ACTION, draw, settle=True, record=True)
    return cell, draw, outcome, trace


def test_recording_does_not_change_the_throw(recorded):
    cell, draw, outcome, trace = recorded
    plain, none = cell.run(0.1, ACTION, draw, settle=True)
    assert none is None
    assert plain.details == outcome.details and plain.reason == outcome.reason


def test_trace_is_consistent(recorded):
    cell, _, outcome, trace = recorded
    n = len(trace.time)
    assert (
        trace.stone.shape == (n, 2) and trace.gripper.shape == (n, 2) and trace.angle.shape == (n,)
    )
    assert np.all(np.diff(trace.time) > 0)
    assert trace.time[0] == 0.0 < trace.release_time < trace.time[-1]
    held = trace.time < trace.release_time
    # the stone rides at the tool centre point until the release
    assert np.array_equal(trace.stone[held], trace.gripper[held])
    x0, h0, _, _ = outcome.details["release"]
    first = int(np.argmax(~held))
    assert trace.stone[first] == pytest.approx((x0, h0), abs=1e-12)
    assert trace.time[-1] - trace.release_time == pytest.approx(outcome.details["sim_time"])
    assert trace.stone[-1, 0] == pytest.approx(outcome.details["rest_x"])


def test_frame_shows_the_stone(recorded):
    cell, _, _, trace = recorded
    view = render.SideView()
    i = len(trace.time) // 3
    img = render.render_frame(trace, cell.config, i, view=view, caption="x")
    w, h = view.size
    assert img.shape == (h, w, 3) and img.dtype == np.uint8
    u, v = (view.px(trace.stone[i]) >> 4)[0]
    patch = img[v - 2 : v + 3, u - 2 : u + 3].reshape(-1, 3).astype(int)
    assert np.any(np.abs(patch - np.array(render._STONE)).sum(axis=1) < 30)
    empty = render.render_frame(trace, cell.config, i, view=view)
    other = render.render_frame(trace, cell.config, len(trace.time) - 1, view=view)
    assert not np.array_equal(empty, other)


def test_frames_strobe_and_files(recorded, tmp_path):
    cell, _, _, trace = recorded
    view = render.SideView(scale=300.0)
    frames = render.render_frames(trace, cell.config, fps=20, slow_motion=1.0, view=view)
    duration = trace.time[-1] - trace.time[0]
    assert abs(len(frames) - duration * 20) <= 2
    assert all(f.shape == frames[0].shape for f in frames)
    strobe = render.render_strobe(trace, cell.config, view=view, caption="direct")
    assert strobe.shape == frames[0].shape
    render.save_gif(frames, tmp_path / "t.gif", fps=20)
    from PIL import Image

    with Image.open(tmp_path / "t.gif") as im:
        assert im.n_frames == len(frames) and im.size == (view.size[0], view.size[1])
    render.save_mp4(frames, tmp_path / "t.mp4", fps=20)
    assert (tmp_path / "t.mp4").stat().st_size > 0


def test_bucket_view_draws_the_stones_in_the_bucket():
    pytest.importorskip("sims.bucket_view")
    cell = RimCell(seed=0)
    empty = cell.bucket_view(rng=np.random.default_rng(0))
    assert empty.dtype == np.uint8 and empty.ndim == 3
    rng = np.random.default_rng(3)
    while not cell.bucket:
        cell.throw(cell.next_object(), cell.space.action.sample(rng))
    full = cell.bucket_view(rng=np.random.default_rng(0))
    assert full.shape == empty.shape and not np.array_equal(full, empty)
    cell.empty_bucket()
    assert np.array_equal(cell.bucket_view(rng=np.random.default_rng(0)), empty)


def test_following_a_throw_does_not_change_its_outcome():
    cell = RimCell(seed=2)
    rng = np.random.default_rng(2)
    longer = 0
    for _ in range(40):
        s, a, draw = cell.next_object(), cell.space.action.sample(rng), cell.draw()
        r1, _ = cell.run(s, a, draw)
        r2, _ = cell.run(s, a, draw, follow=True)
        assert (r1.code, r1.reason) == (r2.code, r2.reason)
        assert r1.details["rim_contacts"] == r2.details["rim_contacts"]
        assert r2.details["rest_x"] is not None
        longer += r2.details["steps"] > r1.details["steps"]
    assert longer > 0
