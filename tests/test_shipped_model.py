"""The shipped learned insertion (models/insertion_gmr.npz, what make demo's assembly uses on a clean clone) is the one
`python -m diagrams.make_insertion_model` makes from the current defaults, and that command's code path fits a
certified model."""
from dataclasses import replace

import numpy as np

from diagrams.assembly_cell import AssemblyCellConfig
from diagrams.insertion_rig import make_controller
from diagrams.make_insertion_model import KEY, MODEL, make_model, model_key
from leafsystems.admittance.gmr import GmrModel
from leafsystems.common.io import read_json


def _jsonable(o):
    """The key as JSON gives it back (tuples → lists)."""
    import json

    return json.loads(json.dumps(o))


def test_the_shipped_model_matches_the_current_defaults():
    """A change of any default the model depends on (the station, the demonstrator, the fit) without running the
    command again fails here."""
    stored = read_json(KEY)
    assert stored["command"] == "python -m diagrams.make_insertion_model"
    config = AssemblyCellConfig().insertion
    assert {k: stored[k] for k in ("demonstrations", "fit")} == _jsonable(model_key(config, 0))
    make_controller(config, GmrModel.load(MODEL))  # certified for the loop it runs in (raises otherwise)


def test_the_commands_code_path_fits_a_certified_model(tmp_path):
    """Two short demonstrations through the command's code path: a certified model with the shipped one's layout."""
    config = replace(AssemblyCellConfig().insertion, demo_depth_mm=2.0, demo_timeout_s=1.5, n_components=2)
    model, key = make_model(config, tmp_path / "demos", n_demos=3)
    shipped = GmrModel.load(MODEL)
    assert model.input_dim == shipped.input_dim and model.output_dim == shipped.output_dim
    assert key["demonstrations"]["seed"] == 0 and key["fit"]["demonstrations"] == 3
    assert np.all(np.isfinite(model.predict(np.zeros(6))))
