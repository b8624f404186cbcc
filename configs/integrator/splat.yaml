# 3D Gaussian splatting's rasteriser: EWA projection (0.3 px² dilation), 4-px tiles (the paper:
# 16; docs/methods.md) with depth-sorted lists, front-to-back compositing (α ≤ 0.99, α < 1/255
# skipped, stop at T < 1e-4).
# Draws whole images from a camera, so it pairs only with fields of Gaussians (SplatGaussians)
# and trains on whole views. No fixed per-ray budget: Gaussians composited per pixel are
# recorded as the evaluation counts. backend: numba (the default) is this rasteriser compiled for
# the CPU (methods/integrators/splat_numba.py; the same image and gradients to float rounding);
# torch is the reference route in torch ops (methods/integrators/splat.py); gsplat the gsplat
# package's CUDA rasteriser (an optional extra, on a GPU where it is installed).
name: splat
n_color: null
backend: numba
impl:
  _target_: nvsbench.methods.integrators.splat.Splat
  tile: 4
  near: 0.2
  dilation: 0.3
  backend: ${..backend}
