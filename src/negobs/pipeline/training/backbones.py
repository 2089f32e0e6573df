"""Interchangeable backbones: each returns the stride-16 and stride-32 feature maps.

* ``CSPDarknetTiny`` is the backbone of Darknet's ``yolov4-tiny.cfg`` layer by layer:
  conv-BN-leaky, three CSP blocks (route ``groups=2 group_id=1``, two 3x3 convs, concat,
  1x1 conv, concat with the block input) each followed by a 2x2 max-pool, then the 3x3
  512-channel conv. ``width`` scales every channel count (1.0 = the cfg).
* ``resnet_backbone`` and ``densenet_backbone`` are torchvision's own ``ResNet`` and
  ``DenseNet`` constructors (random init, no weights) cut before their classifiers.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


def _ch(channels: int, width: float) -> int:
    """``channels`` scaled by ``width``, rounded to a multiple of 8 (at least 8)."""
    return max(8, int(round(channels * width / 8)) * 8)


class ConvBNLeaky(nn.Module):
    """Darknet's ``[convolutional] batch_normalize=1 activation=leaky``."""

    def __init__(self, c_in: int, c_out: int, k: int = 3, s: int = 1) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, k, s, k // 2, bias=False)
        self.bn = nn.BatchNorm2d(c_out, eps=1e-3, momentum=0.03)
        self.act = nn.LeakyReLU(0.1, inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class CSPTinyBlock(nn.Module):
    """One CSP block of yolov4-tiny (cfg layers e.g. 2-9); returns (pooled, 1x1 output).

    ``x = conv3x3(c)``; ``y = second half of x's channels``; ``y1 = conv3x3(c/2)(y)``;
    ``y2 = conv3x3(c/2)(y1)``; ``z = conv1x1(c)(cat[y2, y1])``; ``out = maxpool(cat[x, z])``.
    """

    def __init__(self, c_in: int, c: int) -> None:
        super().__init__()
        self.conv = ConvBNLeaky(c_in, c, 3)
        self.conv1 = ConvBNLeaky(c // 2, c // 2, 3)
        self.conv2 = ConvBNLeaky(c // 2, c // 2, 3)
        self.conv3 = ConvBNLeaky(c, c, 1)
        self.pool = nn.MaxPool2d(2, 2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.conv(x)
        half = x.shape[1] // 2
        y1 = self.conv1(x[:, half:])  # route groups=2 group_id=1
        y2 = self.conv2(y1)
        z = self.conv3(torch.cat([y2, y1], dim=1))
        return self.pool(torch.cat([x, z], dim=1)), z


class CSPDarknetTiny(nn.Module):
    """CSPDarknet53-tiny (yolov4-tiny.cfg layers 0-35 up to the neck)."""

    def __init__(self, width: float = 1.0) -> None:
        super().__init__()
        c = [_ch(n, width) for n in (32, 64, 128, 256, 512)]
        self.stem = nn.Sequential(ConvBNLeaky(3, c[0], 3, 2), ConvBNLeaky(c[0], c[1], 3, 2))
        self.block1 = CSPTinyBlock(c[1], c[1])  # out 2*c1 at stride 8
        self.block2 = CSPTinyBlock(2 * c[1], c[2])  # out 2*c2 at stride 16
        self.block3 = CSPTinyBlock(2 * c[2], c[3])  # out 2*c3 at stride 32; z at stride 16
        self.conv = ConvBNLeaky(2 * c[3], c[4], 3)
        self.channels = (c[3], c[4])

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.stem(x)
        x, _ = self.block1(x)
        x, _ = self.block2(x)
        x, route16 = self.block3(x)
        return route16, self.conv(x)


class ResNetFeatures(nn.Module):
    """A torchvision ResNet without avgpool/fc: (layer3, layer4) = strides 16 and 32."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool)
        self.layer1, self.layer2 = net.layer1, net.layer2
        self.layer3, self.layer4 = net.layer3, net.layer4

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c3 = self.layer3(self.layer2(self.layer1(self.stem(x))))
        return c3, self.layer4(c3)


def resnet_backbone(
    block: str = "bottleneck",
    layers: tuple[int, ...] | list[int] = (3, 4, 6, 3),
    width: float = 1.0,
    width_per_group: int = 64,
) -> nn.Module:
    """A torchvision ``ResNet`` (``layers`` blocks per stage; ResNet-50 by default).

    ``width`` scales the planes of every stage (1.0 = torchvision's 64/128/256/512); the
    stem keeps torchvision's 64 channels.
    """
    from torchvision.models.resnet import (  # lazy: optional extra [train]
        BasicBlock,
        Bottleneck,
        ResNet,
    )

    blocks = {"basic": BasicBlock, "bottleneck": Bottleneck}
    if block not in blocks:
        raise ValueError(f"resnet block must be one of {sorted(blocks)}, got {block!r}")

    class ScaledResNet(ResNet):
        def _make_layer(self, blk, planes, n, stride=1, dilate=False):  # noqa: ANN001
            return super()._make_layer(blk, _ch(planes, width), n, stride, dilate)

    net = ScaledResNet(blocks[block], list(layers), width_per_group=width_per_group)
    return ResNetFeatures(net)


class DenseNetFeatures(nn.Module):
    """A torchvision DenseNet's features split at transition3: strides 16 and 32."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        f = net.features
        self.to16 = nn.Sequential(
            f.conv0, f.norm0, f.relu0, f.pool0,
            f.denseblock1, f.transition1, f.denseblock2, f.transition2, f.denseblock3,
        )
        self.to32 = nn.Sequential(f.transition3, f.denseblock4, f.norm5, nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c16 = self.to16(x)
        return c16, self.to32(c16)


def densenet_backbone(
    growth_rate: int = 32,
    block_config: tuple[int, ...] | list[int] = (6, 12, 48, 32),
    num_init_features: int = 64,
    bn_size: int = 4,
) -> nn.Module:
    """A torchvision ``DenseNet`` (DenseNet-201 by default)."""
    from torchvision.models.densenet import DenseNet  # lazy: optional extra [train]

    net = DenseNet(
        growth_rate=growth_rate,
        block_config=tuple(block_config),
        num_init_features=num_init_features,
        bn_size=bn_size,
    )
    return DenseNetFeatures(net)


def _feature_channels(backbone: nn.Module) -> tuple[int, int]:
    """Channels of the two feature maps, from one tiny forward pass."""
    was_training = backbone.training
    backbone.eval()
    with torch.no_grad():
        c16, c32 = backbone(torch.zeros(1, 3, 64, 64))
    backbone.train(was_training)
    return int(c16.shape[1]), int(c32.shape[1])


def build_backbone(name: str, config: dict[str, Any]) -> tuple[nn.Module, tuple[int, int]]:
    """The backbone ``name`` (tinyyolo|resnet|densenet) and its (c16, c32) channels."""
    if name == "tinyyolo":
        net = CSPDarknetTiny(width=float(config.get("width", 1.0)))
        return net, net.channels
    if name == "resnet":
        net = resnet_backbone(
            block=config.get("block", "bottleneck"),
            layers=tuple(config.get("layers", (3, 4, 6, 3))),
            width=float(config.get("width", 1.0)),
            width_per_group=int(config.get("width_per_group", 64)),
        )
    elif name == "densenet":
        net = densenet_backbone(
            growth_rate=int(config.get("growth_rate", 32)),
            block_config=tuple(config.get("block_config", (6, 12, 48, 32))),
            num_init_features=int(config.get("num_init_features", 64)),
            bn_size=int(config.get("bn_size", 4)),
        )
    else:
        raise ValueError(f"unknown backbone {name!r}: expected tinyyolo, resnet or densenet")
    return net, _feature_channels(net)
