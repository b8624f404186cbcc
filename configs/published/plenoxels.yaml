# Published per-scene test metrics of the paper behind configs/field/plenoxels.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB, SSIM in [0, 1].
field: plenoxels
label: Plenoxels (Fridovich-Keil et al. 2022)
paper: "Fridovich-Keil, Yu, Tancik, Chen, Recht, Kanazawa. Plenoxels: Radiance Fields without Neural Networks. CVPR 2022, arXiv 2112.05131"
table: "Supplementary, per-scene synthetic-scene table; mean in Table 1"
protocol: "800x800, 200 test views per scene, white background"
budget: "Sparse grid upsampled to 512^3 with pruning, RMSProp, about 11 min per scene on one NVIDIA Titan RTX"
source: "Transcribed from the paper's supplementary table (not cross-checked against a second copy here); the eight scenes average to the paper's 31.71 / 0.958"
mean: {psnr: 31.71, ssim: 0.958}
scenes:
  chair: {psnr: 33.98, ssim: 0.977}
  drums: {psnr: 25.35, ssim: 0.933}
  ficus: {psnr: 31.83, ssim: 0.976}
  hotdog: {psnr: 36.43, ssim: 0.980}
  lego: {psnr: 34.10, ssim: 0.975}
  materials: {psnr: 29.14, ssim: 0.949}
  mic: {psnr: 33.26, ssim: 0.985}
  ship: {psnr: 29.62, ssim: 0.890}
