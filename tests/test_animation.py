"""``swimbench animate``: a GIF of several policies side by side."""

import json

import numpy as np
import pytest
from PIL import Image

from swimbench.cli import main
from swimbench.gaits import GaitPolicy, bfg


def test_animate_writes_one_frame_per_stride_and_replays_actions(tmp_path, capsys):
    actions = tmp_path / "actions.json"
    actions.write_text(json.dumps({"actions": GaitPolicy(bfg()).actions(1000).tolist()}))
    out = tmp_path / "swim.gif"
    assert main(["animate", "bfg", str(actions), "-o", str(out), "--every", "100",
                 "--dpi", "30", "--labels", "BFG", "BFG replayed"]) == 0
    printed = capsys.readouterr().out
    # the recorded actions of BFG replay to BFG's return, under the titles given
    assert "BFG: return 111.05" in printed and "BFG replayed: return 111.05" in printed
    assert f"wrote {out}" in printed
    with Image.open(out) as gif:
        assert gif.n_frames == 11  # steps 0, 100, ..., 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["actions.json", "swim.gif"]


@pytest.mark.parametrize("links, body", [(3, "low Re"), (4, "low Re, 4 links")])
def test_every_frame_is_titled_with_the_swimmer_and_its_time(tmp_path, monkeypatch, links, body):
    from matplotlib.animation import PillowWriter

    from swimbench import animation

    titles, grab = [], PillowWriter.grab_frame

    def grab_titled(self, **kwargs):
        titles.append(self.fig._suptitle.get_text())
        grab(self, **kwargs)

    monkeypatch.setattr(PillowWriter, "grab_frame", grab_titled)
    episodes = animation.record([("BFG", GaitPolicy(bfg(links)))], "low", "distance", links)
    animation.animate(episodes, "low", "distance", tmp_path / "swim.gif", every=500, dpi=20,
                      links=links)
    assert titles == [f"{body}, distance task: t = {t:4.1f} s" for t in (0.0, 20.0, 40.0)]


def test_animate_refuses_bad_actions_and_a_non_gif(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"actions": np.zeros((10, 1)).tolist()}))  # a one-joint swimmer
    assert main(["animate", str(bad), "-o", str(tmp_path / "x.gif")]) == 2
    assert "one per joint" in capsys.readouterr().err
    assert main(["animate", "bfg", "-o", str(tmp_path / "x.png")]) == 2
    assert "ending in .gif" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.gif"))
