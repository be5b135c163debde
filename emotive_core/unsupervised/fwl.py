"""Flow-warp loss (Stoffregen et al., "Reducing the Sim-to-Real Gap for Event Cameras", ECCV 2020).

`FWL = var(IWE of the warped events) / var(IWE of the unwarped events)`: above 1 the warp sharpens
the image (the motion explains the events), 1 for zero flow, below 1 it blurs. Both images are
blurred by a Gaussian (sigma 1 px) for the "blurred" figure: bilinear splatting alone favours zero
flow at sub-pixel motion (an unwarped event hits one pixel, a warped one spreads over four).
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor

from emotive_core.unsupervised.iwe import gaussian_blur, image_of_warped_events

#: blur of the "blurred" FWL, px (issue 12: sigma 1 px)
BLUR_SIGMA_PX = 1.0


@dataclass(frozen=True)
class FlowWarpLoss:
    """FWL of one warp: `plain` (bilinear IWE) and `blurred` (both images blurred, sigma 1 px)."""

    plain: float
    blurred: float


class ReferenceImage:
    """The unwarped IWE of a window's events and its variances, computed once per window."""

    def __init__(self, xy: Tensor, size: tuple[int, int], sigma: float = BLUR_SIGMA_PX) -> None:
        self.size, self.sigma = (int(size[0]), int(size[1])), float(sigma)
        img = image_of_warped_events(xy.detach(), self.size)
        self.image = img
        self.var_plain = float(img.var(unbiased=False))
        self.var_blurred = float(gaussian_blur(img, self.sigma).var(unbiased=False))

    def fwl(self, warped_xy: Tensor) -> FlowWarpLoss:
        """FWL of events warped to `warped_xy [N, 2]` (same events, same order)."""
        img = image_of_warped_events(warped_xy.detach(), self.size)
        if self.var_plain <= 0.0:
            return FlowWarpLoss(float("nan"), float("nan"))
        return FlowWarpLoss(
            float(img.var(unbiased=False)) / self.var_plain,
            float(gaussian_blur(img, self.sigma).var(unbiased=False)) / self.var_blurred,
        )


def flow_warp_loss(
    xy: Tensor, warped_xy: Tensor, size: tuple[int, int], sigma: float = BLUR_SIGMA_PX
) -> FlowWarpLoss:
    """FWL of the events `xy [N, 2]` warped to `warped_xy [N, 2]` on an `(H, W)` image."""
    return ReferenceImage(xy, size, sigma).fwl(warped_xy)
