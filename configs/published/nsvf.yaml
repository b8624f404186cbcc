# Published per-scene test metrics of the paper behind configs/field/nsvf.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB, SSIM in [0, 1].
field: nsvf
label: NSVF (Liu et al. 2020)
paper: "Liu, Gu, Lin, Chua, Theobalt. Neural Sparse Voxel Fields. NeurIPS 2020, arXiv 2007.11571"
table: "Supplementary, per-scene Synthetic-NeRF table; mean in Table 1"
protocol: "800x800, 200 test views per scene, white background"
budget: "150k iterations on 8 NVIDIA V100 GPUs (about 2 days) with self-pruning and progressive subdivision"
source: "Transcribed from the paper's supplementary table (not cross-checked against a second copy here); the eight scenes average to 31.74 / 0.953 (Table 1 states 31.75 / 0.953)"
mean: {psnr: 31.75, ssim: 0.953}
scenes:
  chair: {psnr: 33.19, ssim: 0.968}
  drums: {psnr: 25.18, ssim: 0.931}
  ficus: {psnr: 31.23, ssim: 0.973}
  hotdog: {psnr: 37.14, ssim: 0.980}
  lego: {psnr: 32.29, ssim: 0.960}
  materials: {psnr: 32.68, ssim: 0.973}
  mic: {psnr: 34.27, ssim: 0.987}
  ship: {psnr: 27.93, ssim: 0.854}
