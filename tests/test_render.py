"""Frames and animations (`demaddpg render`, issue 3)."""

import jax
import numpy as np
import pytest
from PIL import Image

from demaddpg.tools.cli import main
from demaddpg.envs import make
from demaddpg.envs.render import COLOURS, Renderer, render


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
