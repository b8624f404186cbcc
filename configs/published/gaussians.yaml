# Published per-scene test metrics of the paper behind configs/field/gaussians.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB (the per-scene table gives no SSIM).
field: gaussians
label: 3D Gaussian splatting (Kerbl et al. 2023)
paper: "Kerbl, Kopanas, Leimkühler, Drettakis. 3D Gaussian Splatting for Real-Time Radiance Field Rendering. SIGGRAPH 2023 (ACM TOG 42(4)), arXiv 2308.04079"
table: "Supplementary, per-scene PSNR table for the synthetic scenes (30k iterations)"
protocol: "800x800, 200 test views per scene, white background"
budget: "30k iterations from 100k random points in the scene box, one NVIDIA A6000 (CUDA rasteriser)"
source: "The same eight figures are in NerfBaselines' gaussian_splatting method spec (paper_results), cross-checked there; their mean is 33.31"
mean: {psnr: 33.31, ssim: null}
scenes:
  chair: {psnr: 35.83, ssim: null}
  drums: {psnr: 26.15, ssim: null}
  ficus: {psnr: 34.87, ssim: null}
  hotdog: {psnr: 37.72, ssim: null}
  lego: {psnr: 35.78, ssim: null}
  materials: {psnr: 30.00, ssim: null}
  mic: {psnr: 35.36, ssim: null}
  ship: {psnr: 30.80, ssim: null}
