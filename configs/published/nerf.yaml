# Published per-scene test metrics of the paper behind configs/field/nerf.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB, SSIM in [0, 1].
field: nerf
label: NeRF (Mildenhall et al. 2020)
paper: "Mildenhall, Srinivasan, Tancik, Barron, Ramamoorthi, Ng. NeRF: Representing Scenes as Neural Radiance Fields for View Synthesis. ECCV 2020, arXiv 2003.08934"
table: "Appendix, per-scene breakdown table for the Realistic Synthetic 360 (NeRF-synthetic) scenes; mean in Table 1"
protocol: "800x800, 200 test views per scene, white background, full-resolution training"
budget: "100-300k iterations of 4096 rays (64 coarse + 128 fine samples), 1-2 days on one NVIDIA V100"
source: "Transcribed from the paper's table; the same figures are in NerfBaselines' nerf method spec (paper_results); the eight scenes average to the paper's 31.01 / 0.947"
mean: {psnr: 31.01, ssim: 0.947}
scenes:
  chair: {psnr: 33.00, ssim: 0.967}
  drums: {psnr: 25.01, ssim: 0.925}
  ficus: {psnr: 30.13, ssim: 0.964}
  hotdog: {psnr: 36.18, ssim: 0.974}
  lego: {psnr: 32.54, ssim: 0.961}
  materials: {psnr: 29.62, ssim: 0.949}
  mic: {psnr: 32.91, ssim: 0.980}
  ship: {psnr: 28.65, ssim: 0.856}
