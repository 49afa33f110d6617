import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from colson.eval.records import EpisodeRecord  # noqa: E402
from colson.eval.render import animate, render_side_by_side, render_trajectory  # noqa: E402
from colson.sim.state import CollisionKind, Outcome  # noqa: E402

DT = 0.25


def corridor_record(steps=24, target=0, offset=0.0):
    """A robot walking up a corridor between two wall blocks, a companion target beside it, two others."""
    t = np.arange(steps + 1)[:, None] * DT
    robot = np.hstack([offset + 0.3 * np.sin(t), -3.0 + 1.0 * t])  # (T+1, 2)
    humans = np.stack([
        np.hstack([0.8 + 0 * t, -3.0 + 0.9 * t]),  # the target, walking alongside
        np.hstack([-0.6 + 0 * t, 3.0 - 0.8 * t]),
        np.hstack([0.5 - 0.2 * t, 2.5 - 0.5 * t]),
    ], axis=1)  # (T+1, 3, 2)
    human_vel = np.concatenate([np.zeros((1, 3, 2)), np.diff(humans, axis=0) / DT])
    walls = (np.array([[-3.0, -4.0], [-1.5, -4.0], [-1.5, 4.0], [-3.0, 4.0]]),
             np.array([[1.5, -4.0], [3.0, -4.0], [3.0, 4.0], [1.5, 4.0]]),
             np.array([[-1.5, 4.5], [1.5, 4.5]]))
    return EpisodeRecord(
        case=7, outcome=int(Outcome.SUCCESS), collision_kind=int(CollisionKind.NONE), time=steps * DT,
        rewards=np.zeros(steps), robot_pos=robot, robot_vel=np.diff(robot, axis=0) / DT, human_pos=humans,
        human_vel=human_vel, dmin=np.ones(steps), goal=robot[-1] + [0.0, 0.2], human_goal=humans[-1],
        dt=DT, robot_radius=0.3, human_radius=0.3, v_pref=1.0, discount=0.9**0.25, wall_polygons=walls,
        target=target,
    )


@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_render_trajectory_writes_an_image(tmp_path, suffix):
    out = render_trajectory(corridor_record(), tmp_path / "sub" / f"traj{suffix}", title="companion")
    assert out.exists() and out.stat().st_size > 1000
    if suffix == ".png":
        with Image.open(out) as im:
            assert im.size[0] > 300 and im.size[1] > 300


def test_render_without_target_or_walls(tmp_path):
    rec = corridor_record(target=-1)
    rec.wall_polygons = ()
    assert render_trajectory(rec, tmp_path / "plain.png", time_marks=1.0).stat().st_size > 1000


def test_render_side_by_side(tmp_path):
    recs = [corridor_record(offset=0.0), corridor_record(offset=0.5)]
    out = render_side_by_side(recs, ["w/o guidance", "w/ guidance"], tmp_path / "pair.png")
    with Image.open(out) as im:
        assert im.size[0] > im.size[1]  # panels side by side
    with pytest.raises(ValueError, match="one title per record"):
        render_side_by_side(recs, ["only one"], tmp_path / "bad.png")


def test_bad_suffixes(tmp_path):
    with pytest.raises(ValueError, match="suffix"):
        render_trajectory(corridor_record(), tmp_path / "traj.jpeg")
    with pytest.raises(ValueError, match="suffix"):
        animate(corridor_record(), tmp_path / "anim.avi", progress=False)


def test_animate_gif(tmp_path):
    rec = corridor_record(steps=4)
    out = animate(rec, tmp_path / "anim.gif", fps=2, progress=False)
    assert out.stat().st_size > 1000
    with Image.open(out) as im:
        assert im.n_frames >= 2  # Pillow may merge identical frames, e.g. the held last one
    assert [p.name for p in tmp_path.iterdir()] == ["anim.gif"]  # written beside it, then renamed over it


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path, monkeypatch):
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(RuntimeError, match="needs ffmpeg"):
        animate(corridor_record(steps=3), tmp_path / "anim.mp4", progress=False)
    assert not (tmp_path / "anim.mp4").exists()
