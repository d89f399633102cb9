"""The model registry, the paper's network (docs/conventions.md) and our OdoNet."""

from __future__ import annotations

import warnings

import pytest
import torch

from lidarodom.image import get_spec
from lidarodom.models import LocalResponseNorm, ModelError, create_model, layers, list_models, model_summary
from lidarodom.models.layers import SameConv2d


def test_registry_lists_and_rejects():
    assert {"paper", "odonet"} <= set(list_models())
    with pytest.raises(ModelError, match="unknown model"):
        create_model("nope")
    with pytest.raises(ModelError, match="unexpected keyword"):
        create_model("paper", colour="red")


def test_paper_parameter_count_is_the_papers():
    assert model_summary(create_model("paper"))["parameters"] == 5_027_330


def test_paper_shape_after_each_stage():
    model = create_model("paper").eval()
    x = torch.rand(3, 2, 8, 300)
    shapes = []
    for layer in model.features:
        x = layer(x)
        shapes.append(tuple(x.shape[1:]))
    assert shapes == [(32, 8, 300), (32, 8, 300), (32, 4, 150), (64, 4, 150), (64, 4, 150), (64, 2, 75)]
    assert model.head(x).shape == (3, 2)


def test_paper_layers_are_the_specs():
    model = create_model("paper")
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels, c.kernel_size) for c in convs] == [
        (2, 32, (3, 15)),
        (32, 32, (3, 15)),
        (32, 64, (2, 5)),
        (64, 64, (2, 5)),
    ]
    assert all(c.stride == (1, 1) for c in convs)
    assert sum(isinstance(m, LocalResponseNorm) for m in model.modules()) == 4
    dropout = [m for m in model.modules() if isinstance(m, torch.nn.Dropout)]
    assert len(dropout) == 1 and dropout[0].p == pytest.approx(0.1)
    fcs = [m for m in model.modules() if isinstance(m, torch.nn.Linear)]
    assert [(f.in_features, f.out_features) for f in fcs] == [(9600, 512), (512, 2)]


def test_lrn_matches_torch():
    x = torch.randn(2, 32, 4, 9) * 3
    ref = torch.nn.LocalResponseNorm(5, alpha=1e-4, beta=0.75, k=2.0)(x)
    assert torch.allclose(LocalResponseNorm()(x), ref, atol=1e-6)
    x = torch.randn(2, 7, 3, 3)
    ref = torch.nn.LocalResponseNorm(4, alpha=1.0, beta=0.5, k=1.0)(x)  # even size, TF-like constants
    assert torch.allclose(LocalResponseNorm(4, 1.0, 0.5, 1.0)(x), ref, atol=1e-6)


@pytest.mark.parametrize("kernel", [(2, 5), (3, 15), (2, 2), (1, 4)])
def test_same_conv_matches_torch_same_padding(kernel):
    conv = SameConv2d(3, 4, kernel)
    ref = torch.nn.Conv2d(3, 4, kernel, padding="same")
    ref.load_state_dict(conv.state_dict())
    x = torch.randn(2, 3, 8, 30)
    with warnings.catch_warnings():  # torch warns (once) about its copy for even kernels
        warnings.simplefilter("ignore", UserWarning)
        expected = ref(x)
    assert conv(x).shape == x.shape[:1] + (4,) + x.shape[2:]
    assert torch.allclose(conv(x), expected, atol=1e-6)


@pytest.mark.parametrize("kernel", [(3, 15), (2, 17), (1, 9)])
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("bias", [False, True])
def test_sliced_weight_gradient_equals_onednn(kernel, channels_last, bias, monkeypatch):
    """The wide-kernel path (fp32 training on CPU) gives oneDNN's output and gradients up to float rounding."""
    torch.manual_seed(0)
    conv = SameConv2d(3, 4, kernel, bias=bias)
    x = torch.rand(3, 3, 8, 40)
    if channels_last:
        conv, x = conv.to(memory_format=torch.channels_last), x.contiguous(memory_format=torch.channels_last)
    results = []
    for sliced in (False, True):
        monkeypatch.setattr(layers, "SLICED_WEIGHT_GRAD", sliced)
        conv.zero_grad()
        xx = x.clone().requires_grad_()
        out = conv(xx)
        out.backward(torch.linspace(-1, 1, out.numel()).view_as(out))
        results.append([out, xx.grad, conv.weight.grad] + ([conv.bias.grad] if bias else []))
    for a, b in zip(*results):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-5)
    grad_w = results[1][2]
    assert grad_w.is_contiguous(memory_format=torch.channels_last if channels_last else torch.contiguous_format)


def test_sliced_weight_gradient_only_where_it_applies(monkeypatch):
    calls = []
    monkeypatch.setattr(layers, "wide_kernel_conv2d", lambda *a: calls.append(a) or torch.nn.functional.conv2d(*a))
    conv, x = SameConv2d(2, 4, (3, 15)), torch.rand(1, 2, 8, 30)
    conv(x)  # training, grad enabled, fp32 CPU
    assert len(calls) == 1
    with torch.no_grad():
        conv(x)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        conv(x)
    SameConv2d(2, 4, (2, 5))(x)  # narrow kernels: oneDNN's own weight gradient is fast
    assert len(calls) == 1


@pytest.mark.parametrize("spec_name", ["paper", "vlp16_rows", "full360", "half_degree"])
def test_models_take_their_input_shape_from_the_spec(spec_name):
    shape = (2, *get_spec(spec_name).shape)
    for name in ("paper", "odonet"):
        kwargs = {"width": 8, "fc": 16} if name == "odonet" else {}
        model = create_model(name, input_shape=shape, **kwargs).eval()
        assert model(torch.rand(2, *shape)).shape == (2, 2)


def test_odonet_options_and_channels_last():
    x = torch.rand(4, 2, 8, 300)
    for kwargs in ({"diff_channel": False, "extra_pool": False}, {"width": 16, "fc": 64}, {"early_pool": True}):
        model = create_model("odonet", **kwargs).eval()
        out = model(x)
        cl = model.to(memory_format=torch.channels_last)(x.contiguous(memory_format=torch.channels_last))
        assert torch.allclose(out, cl, atol=1e-4)
    assert model_summary(create_model("odonet"))["parameters"] < 5_027_330
    # early_pool moves the first pool before the second convolution: the same layers, a smaller map there
    early = create_model("odonet", early_pool=True)
    assert model_summary(early)["parameters"] == model_summary(create_model("odonet"))["parameters"]
    assert early.features[:2](torch.cat([x, x[:, :1] - x[:, 1:2]], dim=1)).shape[2:] == (4, 150)
