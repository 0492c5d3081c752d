"""render.views / render.depth_from_mesh, the names issue 15 gives the skybox settings in the config, reach the
renderer as its own options (render.options.views ...); a renderer without them says so."""
from __future__ import annotations

import pytest
import yaml

from ltrrie.core.errors import InputError
from ltrrie.run.config import load_config
from ltrrie.stages.render.stage import RenderOptions


def test_views_and_depth_from_mesh_become_the_skybox_options():
    opts = RenderOptions(backend="skybox", views="level", depth_from_mesh=True)
    assert opts.options == {"views": "level", "depth_from_mesh": True}
    assert RenderOptions(backend="skybox", views="all", options={"views": "all"}).options == {"views": "all"}


def test_disagreeing_values_and_renderers_without_the_option_are_errors():
    with pytest.raises(ValueError, match="disagree"):
        RenderOptions(backend="skybox", views="all", options={"views": "level"})
    with pytest.raises(Exception, match="views"):
        RenderOptions(backend="raycast", views="level")


def test_the_config_key_render_views(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"render": {"backend": "skybox", "views": "all"}}))
    assert load_config(cfg).render["views"] == "all"
    cfg.write_text(yaml.safe_dump({"render": {"backend": "raycast", "views": "all"}}))
    with pytest.raises(InputError, match="views"):
        load_config(cfg)
