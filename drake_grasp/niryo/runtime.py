"""Fast CPU inference for GR-ConvNet behind the detector's model interface.

`runtime_model(model, InferenceConfig(...))` returns an object that `detect(model, ...)`,
`train.evaluate(model, ...)` and `GraspDetector(model=...)` accept in place of the torch module: it
has `.config`, `.eval()` and `__call__(x) -> (q, cos, sin, width)`.

The ONNX path runs an *equivalent* graph, rebuilt at load time from the shipped state_dict (no
second weights file):
- BatchNorm folded into the convolution before it;
- the two stride-2 transposed convolutions rewritten as sub-pixel convolutions (one ordinary
  convolution with s*s*C outputs, then DepthToSpace and a crop). ONNX Runtime's ConvTranspose is a
  generic col2im kernel (conv6 alone took 114 ms of a 154 ms run here); its Conv has the blocked
  NCHWc kernels;
- the last transposed 9x9 convolution (linear, no activation; dropout is the identity at
  inference) composed with the four 2x2 heads into one 10x10 convolution with 4 outputs, padded to
  8 output channels so that the blocked kernel takes it: 0.65 GMAC instead of 1.06.
The rewrite is exact in real arithmetic; in float32 the maps differ from torch's by a few 1e-6 (the
parity test bounds it and checks the top-1 grasps).

The torch module stays the fallback: runtime "torch", or "auto" when onnxruntime is not installed.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
import torch.nn.functional as F

from drake_grasp.niryo.grconvnet import GRConvNet

RUNTIMES = ("auto", "onnx", "torch")


@dataclass(frozen=True)
class InferenceConfig:
    """How GR-ConvNet runs on the CPU. runtime: "auto" (ONNX Runtime when installed, else torch),
    "onnx" (required: an error without onnxruntime) or "torch" (the eager module). threads: intra-op
    threads (None: torch's current setting, at most 2)."""

    runtime: str = "auto"
    threads: int | None = None

    def __post_init__(self):
        if self.runtime not in RUNTIMES:
            raise ValueError(f"runtime must be one of {RUNTIMES}, not {self.runtime!r}")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1, not {self.threads}")


def onnx_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


# ---- the equivalent all-convolution graph -------------------------------------------------------
def _fold_bn(w: torch.Tensor, b: torch.Tensor | None, bn: nn.BatchNorm2d, out_dim: int = 0):
    """Weights and bias of conv-then-BN as one conv (out_dim: the weight's output-channel axis)."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    shape = [1] * w.dim()
    shape[out_dim] = -1
    b = torch.zeros_like(bn.running_mean) if b is None else b
    return w * scale.reshape(shape), (b - bn.running_mean) * scale + bn.bias


def _subpixel_weights(w: torch.Tensor, stride: int, padding: int):
    """ConvTranspose2d weight (Cin, Cout, K, K) -> an ordinary conv weight (s*s*Cout, Cin, T, T),
    the left padding and the tap offsets: output pixel s*m + q of the transposed conv is the
    pixel-shuffled output m, phase q, of the conv over the input padded by -dmin on the left.
    Derivation (per axis): y[n] = sum_k x[i] w[k] over n = s*i + k - p; with n = s*m + q, the input
    index is i = m + d, d = (q + p - k) / s for the k with k = q + p (mod s)."""
    cin, cout, K, _ = w.shape
    s, p = stride, padding
    taps = {q: [(k, (q + p - k) // s) for k in range(K) if (q + p - k) % s == 0] for q in range(s)}
    ds = [d for q in taps for _, d in taps[q]]
    dmin, dmax = min(ds), max(ds)
    T = dmax - dmin + 1
    out = torch.zeros(s * s * cout, cin, T, T, dtype=w.dtype)
    for qy in range(s):
        for qx in range(s):
            ch = torch.arange(cout) * s * s + qy * s + qx  # pixel_shuffle / DepthToSpace "CRD" order
            for ky, dy in taps[qy]:
                for kx, dx in taps[qx]:
                    out[ch, :, dy - dmin, dx - dmin] = w[:, :, ky, kx].T
    return out, -dmin, dmax


def _phase_conv(w: torch.Tensor, bias: torch.Tensor, pad: int, s: int = 2):
    """A stride-1 conv (weight (Co, Ci, T, T), zero padding `pad`) rewritten to act on the
    space-to-depth (phase) domain: input Z[c*s*s + ry*s + rx, b] = X[c, s*b + r], output likewise.
    Output pixel n = s*m + q reads X[n + t - pad] = Z[phase r, block m + f] with
    f = floor((q + t - pad) / s), r = (q + t - pad) mod s. Returns the conv (no padding set) and
    the block offsets' range (fmin, fmax): pad -fmin blocks on the left."""
    n_out, cin, T, _ = w.shape
    taps = {q: [(t, (q + t - pad) // s, (q + t - pad) % s) for t in range(T)] for q in range(s)}
    fs = [f for q in taps for _, f, _ in taps[q]]
    fmin, fmax = min(fs), max(fs)
    F_ = fmax - fmin + 1
    wp = torch.zeros(s * s * n_out, s * s * cin, F_, F_, dtype=torch.float64)
    cin_idx, out_idx = torch.arange(cin) * s * s, torch.arange(n_out) * s * s
    for qy in range(s):
        for qx in range(s):
            oi = out_idx + qy * s + qx
            for ty, fy, ry in taps[qy]:
                for tx, fx, rx in taps[qx]:
                    wp[oi[:, None], (cin_idx + ry * s + rx)[None, :], fy - fmin, fx - fmin] += w[:, :, ty, tx].double()
    conv = nn.Conv2d(s * s * cin, s * s * n_out, F_, bias=True)
    conv.weight.data.copy_(wp.float())
    conv.bias.data.copy_(bias.double().repeat_interleave(s * s).float())
    return conv, fmin, fmax


class _SubpixelDeconv(nn.Module):
    def __init__(self, deconv: nn.ConvTranspose2d, bn: nn.BatchNorm2d, in_size: int):
        super().__init__()
        (s, _), (p, _), (op, _) = deconv.stride, deconv.padding, deconv.output_padding
        K = deconv.kernel_size[0]
        w, b = _fold_bn(deconv.weight.detach(), deconv.bias.detach(), bn, out_dim=1)
        weight, left, dmax = _subpixel_weights(w, s, p)
        self.s = s
        self.out_size = (in_size - 1) * s - 2 * p + K + op
        m_count = -(-self.out_size // s)  # positions m needed per phase
        right = m_count - 1 + dmax - (in_size - 1)
        self.pad = (left, max(right, 0), left, max(right, 0))
        self.conv = nn.Conv2d(weight.shape[1], weight.shape[0], weight.shape[2], bias=True)
        self.conv.weight.data.copy_(weight)
        self.conv.bias.data.copy_(b.repeat_interleave(s * s))

    def forward(self, x):
        y = F.pixel_shuffle(self.conv(F.pad(x, self.pad)), self.s)
        return y[:, :, : self.out_size, : self.out_size]


def _conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    w, b = _fold_bn(conv.weight.detach(), None if conv.bias is None else conv.bias.detach(), bn)
    c = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding, bias=True)
    c.weight.data.copy_(w)
    c.bias.data.copy_(b)
    return c


class _Residual(nn.Module):
    def __init__(self, blk):
        super().__init__()
        self.c1, self.c2 = _conv_bn(blk.conv1, blk.bn1), _conv_bn(blk.conv2, blk.bn2)

    def forward(self, x):
        return self.c2(F.relu(self.c1(x))) + x


class ConvGRConvNet(nn.Module):
    """GR-ConvNet rewritten with ordinary convolutions only (see the module docstring); the same
    function as `net` in eval mode. Output: one (1, 4, s, s) tensor of (q, cos, sin, width)."""

    def __init__(self, net: GRConvNet):
        super().__init__()
        net = net.eval()
        self.config = net.config
        s = net.config.size
        with torch.no_grad():
            self.c1 = self._phase_conv1(net)
            self.c2, self.c3 = _conv_bn(net.conv2, net.bn2), _conv_bn(net.conv3, net.bn3)
            self.res = nn.Sequential(*[_Residual(b) for b in net.res])
            self.d4 = _SubpixelDeconv(net.conv4, net.bn4, s // 4)
            self.d5 = _SubpixelDeconv(net.conv5, net.bn5, self.d4.out_size)
            self.head = self._phase_head(net)

    def _fused_head(self, net) -> nn.Conv2d:
        """conv6 (a stride-1 transposed conv: an ordinary conv with the flipped kernel) then the
        four 2x2 heads, as one (4, C, K+1, K+1) conv with its padding."""
        d6 = net.conv6
        K, p = d6.kernel_size[0], d6.padding[0]
        w6 = d6.weight.detach().flip(2, 3).transpose(0, 1).double()
        heads = [net.q, net.cos, net.sin, net.width]
        wh = torch.cat([h.weight.detach() for h in heads]).double()  # (4, C, 2, 2)
        bh = torch.cat([h.bias.detach() for h in heads]).double()
        kh = wh.shape[2]
        w = torch.zeros(4, w6.shape[1], K + kh - 1, K + kh - 1, dtype=torch.float64)
        for a in range(kh):
            for b in range(kh):
                w[:, :, a:a + K, b:b + K] += torch.einsum("hc,cixy->hixy", wh[:, :, a, b], w6)
        bias = bh + torch.einsum("hcab,c->h", wh, d6.bias.detach().double())
        return w, bias, K - 1 - p

    def _phase_head(self, net, s: int = 2):
        """The fused head applied in the phase domain of d5 (its pixel shuffle never materialised).
        d5's conv computes positions past its output size (the crop of the transposed conv): a
        constant mask zeroes them, as the crop and the head's zero padding would."""
        w, bias, pad = self._fused_head(net)
        conv, fmin, fmax = _phase_conv(w, bias, pad, s)
        blocks_in = -(-self.d5.out_size // s)
        right = (self.config.size // s - 1) + fmax - (blocks_in - 1)
        assert right == -fmin, "the head's block padding is symmetric for GR-ConvNet's sizes"
        conv.padding = (right, right)
        cin = w.shape[1]
        mask = torch.ones(s * s * cin, blocks_in, blocks_in)
        extra = blocks_in * s - self.d5.out_size
        for r in range(s - extra, s):  # phases r whose last block lies past the output
            for other in range(s):
                mask[torch.arange(cin) * s * s + r * s + other, -1, :] = 0.0
                mask[torch.arange(cin) * s * s + other * s + r, :, -1] = 0.0
        self.register_buffer("d5_mask", mask[None])
        return conv

    def _phase_conv1(self, net, s: int = 2) -> nn.Conv2d:
        """conv1 (9x9, 4 -> C at full size, few input channels: a slow shape for the blocked
        kernels) on the space-to-depth input, producing the space-to-depth output."""
        w, b = _fold_bn(net.conv1.weight.detach(), net.conv1.bias.detach(), net.bn1)
        conv, fmin, fmax = _phase_conv(w.double(), b.double(), net.conv1.padding[0], s)
        size = self.config.size
        right = (size // s - 1) + fmax - (size // s - 1)
        assert right == -fmin
        conv.padding = (right, right)
        return conv

    def forward(self, x):
        x = F.pixel_shuffle(F.relu(self.c1(F.pixel_unshuffle(x, 2))), 2)
        x = F.relu(self.c2(x))
        x = F.relu(self.c3(x))
        x = self.res(x)
        x = F.relu(self.d4(x))
        z = F.relu(self.d5.conv(F.pad(x, self.d5.pad))) * self.d5_mask
        return F.pixel_shuffle(self.head(z), 2)


def onnx_bytes(net: GRConvNet) -> bytes:
    """The ONNX model of ConvGRConvNet(net), exported in memory (input "x", output "maps")."""
    conv = ConvGRConvNet(net).eval()
    s = net.config.size
    buf = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(conv, torch.zeros(1, net.config.in_channels, s, s), buf, opset_version=17, dynamo=False,
                          input_names=["x"], output_names=["maps"])
    return buf.getvalue()


def onnx_session(model, threads: int):
    """An ONNX Runtime CPU session of `model` (bytes or a path) as the runtime runs it: `threads`
    intra-op threads, sequential, every graph optimisation, no spinning on one thread."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    if threads == 1:
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])


class OnnxGRConvNet:
    """ONNX Runtime session of the rewritten graph; called like the torch module (a (1, C, s, s)
    tensor or array), returns the four (1, 1, s, s) maps as numpy arrays."""

    runtime = "onnx"

    def __init__(self, net: GRConvNet, threads: int = 1):
        self.config = net.config
        self.threads = int(threads)
        self._session = onnx_session(onnx_bytes(net), self.threads)

    def eval(self):
        return self

    def __call__(self, x):
        x = x.detach().cpu().numpy() if torch.is_tensor(x) else np.asarray(x)
        (maps,) = self._session.run(None, {"x": np.ascontiguousarray(x, dtype=np.float32)})
        return tuple(maps[:, i:i + 1] for i in range(4))


def resolve_threads(threads: int | None) -> int:
    return int(threads) if threads else max(1, min(2, torch.get_num_threads()))


def runtime_model(net, config: InferenceConfig | None = None):
    """The model `detect` runs: the ONNX Runtime session of `net`'s rewritten graph, or `net` itself
    (runtime "torch", or "auto" without onnxruntime). A model that is already a runtime passes."""
    config = config or InferenceConfig()
    if isinstance(net, OnnxGRConvNet):
        return net
    use_onnx = config.runtime == "onnx" or (config.runtime == "auto" and onnx_available())
    if not use_onnx:
        return net
    return OnnxGRConvNet(net, resolve_threads(config.threads))


def warm_up(model, reps: int = 2) -> None:
    """Runs the model on a blank input so that the first real detection pays no first-call cost
    (allocations, kernel selection)."""
    cfg = model.config
    x = torch.zeros(1, cfg.in_channels, cfg.size, cfg.size)
    with torch.no_grad():
        for _ in range(reps):
            model(x)
