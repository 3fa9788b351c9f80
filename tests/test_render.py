"""Frames and animations (`demaddpg render`, issue 3)."""

import jax
import numpy as np
import pytest
from PIL import Image

from demaddpg.tools.cli import main
from demaddpg.envs import make
from demaddpg.envs.render import COLOURS, Renderer, render, scene_extent, states_extent


def _has_colour(frame: np.ndarray, hex_colour: str, tolerance: int = 12) -> bool:
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return bool(np.any(np.all(np.abs(frame.astype(int) - rgb) <= tolerance, axis=-1)))


def test_frame_shows_the_entities_in_their_colours():
    env = make("pie_in_the_face")
    _, state = env.reset(jax.random.key(0))
    renderer = Renderer(env.params, size=200)
    frame = renderer.draw(state)
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    for name in ("vip", "guard", "bystander", "attacker", "goal"):
        assert _has_colour(frame, COLOURS[name]), name
    calm = Renderer(make("shopping_mall").params, size=200).draw(make("shopping_mall").reset(jax.random.key(0))[1])
    assert not _has_colour(calm, COLOURS["attacker"]), "only Pie-in-the-Face has an attacker"
    renderer.close()


@pytest.mark.parametrize("size", [120, 400])
def test_the_title_fits_inside_the_frame(size):
    env = make("random_landmarks", layout="reference")
    renderer = Renderer(env.params, size=size)
    frame = renderer.draw(env.reset(jax.random.key(0))[1])
    box = renderer.title.get_window_extent(renderer=renderer.canvas.get_renderer())
    assert 0 <= box.x0 and box.x1 <= size, (box.x0, box.x1)
    title_rows = frame[: int(0.07 * size)]
    # the text is drawn: dark pixels in the title band, none in its outermost columns
    assert (title_rows.min(axis=-1) < 128).any() and (title_rows[:, [0, -1]] > 200).all()
    renderer.close()


def test_gif_has_the_expected_frames_and_size(tmp_path):
    out = tmp_path / "greedy.gif"
    render(scenario="street", policy="greedy", episodes=2, out=out, size=160)
    with Image.open(out) as gif:
        assert gif.size == (160, 160)
        assert gif.n_frames == 2 * (25 + 1)


def test_cli_render_writes_a_gif(tmp_path):
    out = tmp_path / "noop.gif"
    main(["render", "--scenario", "shopping_mall", "--policy", "noop", "--episodes", "1", "--out", str(out),
          "--size", "120"])
    with Image.open(out) as gif:
        assert gif.size == (120, 120) and gif.n_frames == 26


def test_bad_render_arguments(tmp_path):
    with pytest.raises(ValueError, match="valid policies"):
        render(policy="trained", out=tmp_path / "x.gif")
    with pytest.raises(ValueError, match="valid scenarios"):
        render(scenario="moon", out=tmp_path / "x.gif")
    with pytest.raises(ValueError, match=r"\.gif, \.mp4"):
        render(out=tmp_path / "x.png")
    with pytest.raises(SystemExit, match="valid policies"):
        main(["render", "--policy", "trained", "--out", str(tmp_path / "x.gif")])


def _colour_pixels(frame: np.ndarray, hex_colour: str, tolerance: int = 12) -> int:
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.all(np.abs(frame.astype(int) - rgb) <= tolerance, axis=-1).sum())


def test_street_frame_holds_every_guard_and_building():
    env = make("street")
    _, state = env.reset(jax.random.key(0))
    p = env.params
    # Guard 0 starts 0.3 above the VIP at y = 0.9 (its top edge at 1.28); buildings reach y = 1.25 + 0.05.
    assert float(np.max(np.asarray(state.guard_pos)[:, 1])) == pytest.approx(1.2, abs=1e-6)
    assert scene_extent(p) == pytest.approx(max(1.25 + p.landmark_size, 0.9 + 0.3 + p.guard_size) + 0.05)
    assert states_extent(p, [state]) >= 1.2 + 0.08
    size = 300
    frame = Renderer(p, size=size).draw(state)
    # Axes are 0.93 of the height and square: 2 * extent spans 0.93 * size pixels.
    radius_px = p.guard_size * 0.93 * size / (2 * scene_extent(p))
    whole = p.num_guards * np.pi * radius_px**2
    assert _colour_pixels(frame, COLOURS["guard"]) == pytest.approx(whole, rel=0.2)
    cut = Renderer(p, size=size, extent=1.05).draw(state)  # the old frame: the top guard falls outside
    radius_cut = p.guard_size * 0.93 * size / 2.1
    assert _colour_pixels(cut, COLOURS["guard"]) < 0.85 * p.num_guards * np.pi * radius_cut**2
