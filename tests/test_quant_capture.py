"""Capture (torch.fx), BN folding and the support table: what is accepted, what is refused and how."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from d2d_deploy.errors import QuantizationError, UnsupportedError
from d2d_deploy.quant.capture import capture
from d2d_deploy.quant.fakequant import QuantNet
from d2d_deploy.quant.fold import fold_batchnorm
from d2d_deploy.quant.support_doc import DOC_PATH, render
from testnets import TEST_NETWORKS


def _float_net(model, shape):
    return QuantNet(capture(model, shape), model)


def test_supported_ops_doc_is_the_generated_text():
    assert DOC_PATH.read_text() == render(), "run: python -m d2d_deploy.quant.support_doc --write"


@pytest.mark.parametrize("bias", [False, True])
@pytest.mark.parametrize("groups", [1, 6])
def test_bn_folding_matches_conv_then_bn_in_float64(bias, groups):
    torch.manual_seed(3)
    conv = nn.Conv2d(6, 6, 3, 2, 1, groups=groups, bias=bias).double()
    bn = nn.BatchNorm2d(6).double()
    bn.running_mean.normal_(0, 0.5)
    bn.running_var.uniform_(0.2, 3.0)
    bn.weight.data.uniform_(-2, 2)
    bn.bias.data.normal_(0, 1)
    bn.eval()
    x = torch.randn(3, 6, 11, 13, dtype=torch.float64)
    w, b = fold_batchnorm(conv.weight, conv.bias, bn)
    expected = bn(conv(x))
    folded = F.conv2d(x, w, b, 2, 1, 1, groups)
    assert torch.allclose(folded, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(TEST_NETWORKS))
def test_captured_float_network_equals_the_torch_model(name):
    factory, shape = TEST_NETWORKS[name]
    model = factory(0)
    x = torch.rand(3, *shape)
    with torch.no_grad():
        ref, got = model(x), _float_net(model, shape)(x)
    ref, got = (ref, got) if isinstance(ref, tuple) else ((ref,), (got,))
    for r, g in zip(ref, got):
        assert r.shape == g.shape
        assert torch.allclose(r, g, rtol=1e-4, atol=1e-5)


class PaddingForms(nn.Module):
    def __init__(self):
        super().__init__()
        self.a = nn.Conv2d(1, 3, 4, padding="same")  # even kernel: torch pads 1 before, 2 after
        self.b = nn.Conv2d(3, 3, 3, padding="valid")
        self.c = nn.Conv2d(3, 2, (3, 5), stride=(2, 1), padding=(1, 2))

    def forward(self, x):
        return self.c(F.relu(self.b(self.a(x))))


class FunctionalForms(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 4, 3, padding=1)
        self.drop = nn.Dropout(0.5)
        self.fc = nn.Linear(4 * 5 * 6, 3)

    def forward(self, x):
        y = self.drop(self.conv(x).relu_())
        y = y.contiguous().view(y.size(0), -1)
        return self.fc(y)


@pytest.mark.parametrize("model,shape", [(PaddingForms(), (1, 12, 15)), (FunctionalForms(), (1, 5, 6))])
def test_padding_and_functional_forms(model, shape):
    model.eval()
    x = torch.rand(2, *shape)
    with torch.no_grad():
        assert torch.allclose(model(x), _float_net(model, shape)(x), atol=1e-5)


def test_shared_relu_module_fuses_into_each_layer():
    graph = capture(TEST_NETWORKS["linear_head"][0](0), TEST_NETWORKS["linear_head"][1])
    assert [(layer.name, layer.act) for layer in graph.layers] == [
        ("conv1", "relu"), ("conv2", "relu"), ("fc1", "relu"), ("fc2", "none")]
    assert graph.layers[1].kind == "Conv2d+BatchNorm2d+ReLU"


# -- refusals: the message names the layer, the op and why ----------------------------------------
class Blocks(nn.Module):
    def __init__(self, third: nn.Module):
        super().__init__()
        self.blocks = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), nn.ReLU(), third)

    def forward(self, x):
        return self.blocks(x)


class Named(nn.Module):
    def __init__(self, conv):
        super().__init__()
        self.conv = conv

    def forward(self, x):
        return self.conv(x)


class SigmoidInTheMiddle(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1, self.act, self.conv2 = nn.Conv2d(1, 4, 3), nn.Sigmoid(), nn.Conv2d(4, 2, 1)

    def forward(self, x):
        return self.conv2(self.act(self.conv1(x)))


class WithLSTM(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv, self.rnn = nn.Conv2d(1, 4, 3), nn.LSTM(400, 4)

    def forward(self, x):
        return self.rnn(torch.flatten(self.conv(x), 1))[0]


class ControlFlow(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 4, 3)

    def forward(self, x):
        y = self.conv(x)
        if y.sum() > 0:  # data-dependent
            y = torch.relu(y)
        return y


class DynamicShape(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 4, 3)

    def forward(self, x):
        return self.conv(x)[:, :, : int(x.shape[2]) // 2]


class BatchNormAlone(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv, self.relu, self.bn = nn.Conv2d(1, 4, 3), nn.ReLU(), nn.BatchNorm2d(4)

    def forward(self, x):
        return self.bn(self.relu(self.conv(x)))


class ConstantAdd(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 4, 3)

    def forward(self, x):
        return self.conv(x) + 1.0


class Mul(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 4, 3)

    def forward(self, x):
        y = self.conv(x)
        return y * y


@pytest.mark.parametrize("model,message", [
    (Blocks(nn.Conv2d(4, 4, 3, padding=2, dilation=2)),
     "layer 'blocks.2' (Conv2d): dilation 2 is not supported; supported: 1"),
    (Named(nn.Conv2d(1, 4, 3, padding=1, padding_mode="reflect")),
     "layer 'conv' (Conv2d): padding_mode 'reflect' is not supported; supported: 'zeros'"),
    (Named(nn.Conv2d(1, 4, 9, padding=4)), "layer 'conv' (Conv2d): kernel_size 9 is not supported; supported: 1 to 7"),
    (Named(nn.Conv2d(1, 4, 3, stride=3)), "layer 'conv' (Conv2d): stride 3 is not supported; supported: 1 or 2"),
    (Blocks(nn.Conv2d(4, 8, 3, groups=2)), "layer 'blocks.2' (Conv2d): groups 2 (in_channels 4, out_channels 8) "
                                           "is not supported"),
    (Blocks(nn.MaxPool2d(2, ceil_mode=True)), "layer 'blocks.2' (MaxPool2d): ceil_mode True is not supported"),
    (Blocks(nn.AdaptiveAvgPool2d(2)), "layer 'blocks.2' (AdaptiveAvgPool2d): output_size 2 is not supported"),
    (SigmoidInTheMiddle(), "layer 'act' (Sigmoid): module Sigmoid is not supported; supported: Conv2d"),
    (WithLSTM(), "layer 'rnn' (LSTM): module LSTM is not supported"),
    (ControlFlow(), "model 'model': torch.fx cannot trace the model's forward (data-dependent control flow"),
    (DynamicShape(), "model 'model': torch.fx cannot trace the model's forward"),
    (BatchNormAlone(), "layer 'bn' (BatchNorm2d): BatchNorm2d must directly follow a Conv2d"),
    (ConstantAdd(), "layer 'add' (add): add needs two tensors of the same shape"),
    (Mul(), "layer 'mul' (mul): function mul is not supported"),
])
def test_unsupported_is_one_line_naming_the_layer(model, message):
    shape = (1, 12, 12)
    with pytest.raises(UnsupportedError) as err:
        capture(model, shape)
    text = str(err.value)
    assert text.startswith(message), text
    assert "\n" not in text


def test_wrong_input_shape_names_the_shape():
    with pytest.raises(QuantizationError, match=r"cannot run on input 3,12,12 \(C,H,W\)"):
        capture(Named(nn.Conv2d(1, 4, 3)), (3, 12, 12))


def test_decode_head_must_be_a_three_channel_conv():
    class Fake(Named):
        decode_spec = {"d_max": 5.0, "cell_px": 8}

    with pytest.raises(UnsupportedError, match="must end in a 3-channel Conv2d"):
        capture(Fake(nn.Conv2d(1, 4, 3)), (1, 12, 12))
    graph = capture(Fake(nn.Conv2d(1, 3, 3)), (1, 12, 12))
    assert graph.decode == {"d_max": 5.0, "cell_px": 8} and graph.layers[-1].cap is not None


def test_flatten_only_feeds_linear():
    class FlatRelu(Named):
        def forward(self, x):
            return torch.flatten(self.conv(x), 1).relu()

    with pytest.raises(UnsupportedError, match="ReLU/ReLU6 must directly follow"):
        capture(FlatRelu(nn.Conv2d(1, 2, 3)), (1, 6, 6))

    class FlatConv(Named):
        def forward(self, x):
            return self.conv(torch.flatten(x, 1).view(x.shape[0], 1, 6, 6))

    with pytest.raises(UnsupportedError, match="view/reshape/flatten is only supported as a flatten"):
        capture(FlatConv(nn.Conv2d(1, 2, 3)), (1, 6, 6))


def test_linear_weight_columns_are_permuted_to_hwc():
    """The IR linear weight, applied to the HWC tensor, equals torch's Linear on the CHW flatten."""
    from d2d_deploy.quant.lower import _ir_weight

    rng = np.random.default_rng(0)
    c, h, w, cout = 3, 2, 4, 5
    x = rng.integers(0, 255, (c, h, w))
    wt = rng.integers(-127, 128, (cout, c * h * w))
    expected = wt @ x.reshape(-1)  # torch: CHW flatten
    got = _ir_weight("linear", wt, (c, h, w)).astype(np.int64) @ x.transpose(1, 2, 0).reshape(-1)
    assert np.array_equal(got, expected)
