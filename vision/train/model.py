"""roep's detector: a CenterNet-style one-stage network sized for two CPU cores.

The 256x256 view is folded 4x4 into 48 channels (space-to-depth) so that every later layer
works at 64x64 or coarser while a 3-pixel marble still reaches the first convolution intact.
A small encoder (64 -> 32 -> 16) and a two-step decoder with skips bring the features back to
64x64, where the heads read one heatmap per class, the box size and the sub-cell offset.

`head_conv` puts a 3x3 convolution in front of the class head and another in front of the box
heads (CenterNet's own layout): the small objects' boxes are 1-5 pixels tall, so at IoU 0.5 a
fraction of a pixel matters, and a 1x1 head reads only one 4x4 cell's features.
"""
import torch
import torch.nn as nn
import torch.nn.functional as F

STRIDE = 4


def conv(cin, cout, stride=1, dilation=1):
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class Detector(nn.Module):
    def __init__(self, classes: int, width: int = 32, head_conv: bool = False):
        super().__init__()
        w = width
        self.a = nn.Sequential(conv(3 * STRIDE * STRIDE, w), conv(w, w))
        self.b = nn.Sequential(conv(w, 2 * w, 2), conv(2 * w, 2 * w))
        self.c = nn.Sequential(conv(2 * w, 3 * w, 2), conv(3 * w, 3 * w), conv(3 * w, 3 * w, dilation=2))
        self.lat_c = nn.Conv2d(3 * w, 2 * w, 1)
        self.up_b = conv(2 * w, 2 * w)
        self.lat_b = nn.Conv2d(2 * w, w, 1)
        self.up_a = conv(w, w)
        self.heat_in = conv(w, w) if head_conv else nn.Identity()
        self.box_in = conv(w, w) if head_conv else nn.Identity()
        self.heat = nn.Conv2d(w, classes, 1)
        self.size = nn.Conv2d(w, 2, 1)
        self.offset = nn.Conv2d(w, 2, 1)
        # Focal-loss practice: start every class near p = 0.01 so the loss is not swamped early.
        nn.init.constant_(self.heat.bias, -4.6)

    def forward(self, x):
        """x: [B,3,256,256] normalised. Returns raw heat logits, log-size (pixels) and offset."""
        return self.folded(F.pixel_unshuffle(x, STRIDE))

    def folded(self, f):
        """The same on the view already folded 4x4 ([B,48,64,64], as `pixel_unshuffle` lays it
        out): training folds its batches while copying them, which saves a pass over them."""
        a = self.a(f)
        b = self.b(a)
        c = self.c(b)
        b2 = self.up_b(b + F.interpolate(self.lat_c(c), scale_factor=2, mode="nearest"))
        a2 = self.up_a(a + F.interpolate(self.lat_b(b2), scale_factor=2, mode="nearest"))
        box = self.box_in(a2)
        return self.heat(self.heat_in(a2)), self.size(box), self.offset(box), c


MEAN = (0.5, 0.5, 0.5)
STD = (0.25, 0.25, 0.25)


class Exported(nn.Module):
    """What the ONNX graph computes: uint8-range RGB in, peak-suppressed class scores, box sizes
    in pixels, offsets in cells and `features` out: the per-class score maps before peak
    suppression, max-pooled to 4x4 (what the RL agent's `pixels` observation reads)."""

    def __init__(self, net: Detector):
        super().__init__()
        self.net = net
        self.register_buffer("mean", torch.tensor(MEAN).view(1, 3, 1, 1) * 255.0)
        self.register_buffer("std", torch.tensor(STD).view(1, 3, 1, 1) * 255.0)

    def forward(self, image):
        x = (image - self.mean) / self.std
        heat, size, offset, c = self.net(x)
        heat = torch.sigmoid(heat)
        peaks = heat * (F.max_pool2d(heat, 3, 1, 1) == heat).to(heat.dtype)
        # The dense class evidence, not the encoder's 96 channels: from those (max- or
        # mean-pooled, 1,536 numbers) the RL agent never learnt which object was in view (L4
        # 71.5%, session 5). Max, not mean: a 3-pixel key lights one of the 64x64 cells, and a
        # mean would dilute it among 255 cells of table. No thresholds, no boxes, no NMS.
        features = F.adaptive_max_pool2d(heat, 4)
        return peaks, torch.exp(size), offset, features
