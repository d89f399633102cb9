"""The bundled model is the file it was and computes what it did: known answers, fp32.

The digest and the outputs were taken before the models' shared blocks were reorganised; a
refactor of the network code must leave the checkpoint loading strictly (same module names,
same state_dict keys) and the outputs unchanged to float rounding.
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch

from lidarodom.models import create_model
from lidarodom.models.bundled import bundled_model_path
from lidarodom.models.checkpoint import build_model, load_checkpoint

DEFAULT_PT_SHA256 = "96e07f2094fbb424b6ae103a428fb1478414c2e811bd94586258217f7bdb8fa8"
# sha256 of the checkpoint's state_dict keys joined by newlines, in their stored order
STATE_KEYS_SHA256 = "b44c4d325a1c7cfcdb5424948d7599e999ed1b48524c53311813ccbb5f02bae9"

# model(x) of the bundled corrnet for x = default_rng(0).random((3, 2, 8, 300), float32):
# standardised speed, yaw rate and their log sigmas (docs/conventions.md, "The network output")
KNOWN_OUTPUT = np.array(
    [
        [-1.894728, -0.006559312, -2.0570273, -1.7200449],
        [-2.105989, -0.21715772, -2.1355739, -1.7070729],
        [-2.0838704, -0.016929746, -2.1561675, -1.7388083],
    ],
    dtype=np.float32,
)


def test_the_bundled_file_is_the_known_one():
    digest = hashlib.sha256(bundled_model_path().read_bytes()).hexdigest()
    assert digest == DEFAULT_PT_SHA256


def test_the_bundled_weights_load_strictly_into_todays_network():
    ckpt = load_checkpoint("default")
    assert hashlib.sha256("\n".join(ckpt.model_state).encode()).hexdigest() == STATE_KEYS_SHA256
    model = create_model(ckpt.model_name, **ckpt.model_kwargs)
    result = model.load_state_dict(ckpt.model_state, strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    assert list(model.state_dict()) == list(ckpt.model_state)  # module names and order as saved


def test_the_bundled_model_gives_its_known_answer():
    model = build_model(load_checkpoint("default"))
    x = torch.from_numpy(np.random.default_rng(0).random((3, 2, 8, 300), dtype=np.float32))
    with torch.no_grad():
        out = model(x.to(torch.float32)).numpy()
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, KNOWN_OUTPUT, rtol=0, atol=1e-5)
