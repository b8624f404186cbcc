# Published per-scene test metrics of the paper behind configs/field/dvgo.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB, SSIM in [0, 1].
field: dvgo
label: DVGO (Sun et al. 2022)
paper: "Sun, Sun, Chen. Direct Voxel Grid Optimization: Super-fast Convergence for Radiance Fields Reconstruction. CVPR 2022, arXiv 2111.11215"
table: "Supplementary, per-scene Synthetic-NeRF table; mean in Table 1"
protocol: "800x800, 200 test views per scene, white background"
budget: "5k coarse + 20k fine iterations of 8192 rays, 160^3 fine grid, about 15 min per scene on one NVIDIA RTX 2080 Ti"
source: "Transcribed from the paper's supplementary table (not cross-checked against a second copy here); the eight scenes average to the paper's 31.95 / 0.957"
mean: {psnr: 31.95, ssim: 0.957}
scenes:
  chair: {psnr: 34.09, ssim: 0.977}
  drums: {psnr: 25.44, ssim: 0.930}
  ficus: {psnr: 32.78, ssim: 0.978}
  hotdog: {psnr: 36.74, ssim: 0.980}
  lego: {psnr: 34.64, ssim: 0.976}
  materials: {psnr: 29.57, ssim: 0.951}
  mic: {psnr: 33.20, ssim: 0.983}
  ship: {psnr: 29.13, ssim: 0.879}
