"""The shipped URDF is current (generated from the DH table of config/hydroarm.yaml)."""

from hydroarm_control.model import load_config
from hydroarm_control.model.urdf import generate_urdf, shipped_urdf_path


def test_shipped_urdf_is_generated_from_the_current_config() -> None:
    assert shipped_urdf_path().read_text(encoding="utf-8") == generate_urdf(load_config())
