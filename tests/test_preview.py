"""`ltrrie preview`: the HTML page names every sheet it shows, and the sheets show what they claim (red target and
green receptacle boxes on the pair sheets, reasons on the dropped sheets)."""
import re

import cv2
import numpy as np

from ltrrie.core import layout
from ltrrie.cli import main
from ltrrie.stages.detect import detect_env
from ltrrie.synth import rooms as synthetic
from ltrrie.stages.filters import filter_env
from ltrrie.stages.pairing import pair_env


def test_preview(tmp_path, capsys):
    for env in ("e0", "e1"):
        synthetic.write_env(tmp_path, env, cameras=[synthetic.Camera((0, 0, 1), y) for y in (-30, -15, 0, 15, 30)])
        detect_env(tmp_path, env)
        filter_env(tmp_path, env)
        pair_env(tmp_path, env, seed=1)
    assert main(["preview", str(tmp_path), "--env", "e1"]) == 0
    index = tmp_path / "preview" / "index.html"
    assert str(index) in capsys.readouterr().out
    page = index.read_text()
    srcs = re.findall(r"<img src='([^']+)'", page)
    assert srcs and all((index.parent / s).exists() for s in srcs)
    assert {s.split("/")[1].split("_")[0] for s in srcs} == {"kept", "dropped", "pairs"}
    assert all(s.startswith("e1/") for s in srcs) and "e0_v" not in page
    assert "tiny" in page and "occluded" in page  # the reasons are listed
    sheet = cv2.imread(str(index.parent / "e1" / "pairs_00.png"))
    red = (sheet[..., 2] > 200) & (sheet[..., 1] < 30) & (sheet[..., 0] < 30)
    green = (sheet[..., 1] > 180) & (sheet[..., 2] < 30) & (sheet[..., 0] < 30)
    assert red.sum() > 100 and green.sum() > 100
    # target boxes on the left half of each pair tile, receptacle boxes on the right half
    cols_red, cols_green = np.nonzero(red)[1], np.nonzero(green)[1]
    tile = 2 * 320 + 6 + 4
    assert np.median(cols_red % tile) < 320 < np.median(cols_green % tile)
    assert (layout.env_dir(tmp_path, "e1") / layout.PAIRS).exists()
