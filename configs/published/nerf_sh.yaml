# Published per-scene test metrics of the paper behind configs/field/nerf_sh.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB, SSIM in [0, 1].
field: nerf_sh
label: NeRF-SH (Yu et al. 2021, PlenOctrees)
paper: "Yu, Li, Tancik, Li, Ng, Kanazawa. PlenOctrees for Real-time Rendering of Neural Radiance Fields. ICCV 2021, arXiv 2103.14024"
table: "Supplementary, per-scene NeRF-synthetic table, row NeRF-SH (the SH-output NeRF before octree conversion); mean in Table 1"
protocol: "800x800, 200 test views per scene, white background"
budget: "NeRF-scale training of the SH-output MLP (JAX), on GPUs"
source: "Transcribed from the paper's supplementary table (not cross-checked against a second copy here); the eight scenes average to the paper's 31.57 / 0.952"
mean: {psnr: 31.57, ssim: 0.952}
scenes:
  chair: {psnr: 33.98, ssim: 0.974}
  drums: {psnr: 25.17, ssim: 0.927}
  ficus: {psnr: 30.72, ssim: 0.968}
  hotdog: {psnr: 36.75, ssim: 0.978}
  lego: {psnr: 32.77, ssim: 0.966}
  materials: {psnr: 29.95, ssim: 0.955}
  mic: {psnr: 34.04, ssim: 0.983}
  ship: {psnr: 29.21, ssim: 0.868}
