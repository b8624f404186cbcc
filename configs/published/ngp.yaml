# Published per-scene test metrics of the paper behind configs/field/ngp.yaml (NeRF-synthetic).
# Read by nvsbench.bench.stats.published; never edited by code. PSNR in dB (the paper gives no SSIM).
field: ngp
label: Instant-NGP (Müller et al. 2022)
paper: "Müller, Evans, Schied, Keller. Instant Neural Graphics Primitives with a Multiresolution Hash Encoding. SIGGRAPH 2022 (ACM TOG 41(4)), arXiv 2201.05989"
table: "Table 2, row 'Ours: Hash' after 5 min of training"
protocol: "800x800, 200 test views per scene; trained with random background colours and, per NerfBaselines' note, evaluated on a black rather than white background"
budget: "5 min per scene on one NVIDIA RTX 3090 (fully fused CUDA MLP, occupancy grid)"
source: "Transcribed from the paper's Table 2; the same figures are in NerfBaselines' instant_ngp method spec (paper_results); the eight scenes average to the paper's 33.18"
mean: {psnr: 33.18, ssim: null}
scenes:
  chair: {psnr: 35.00, ssim: null}
  drums: {psnr: 26.02, ssim: null}
  ficus: {psnr: 33.51, ssim: null}
  hotdog: {psnr: 37.40, ssim: null}
  lego: {psnr: 36.39, ssim: null}
  materials: {psnr: 29.78, ssim: null}
  mic: {psnr: 36.22, ssim: null}
  ship: {psnr: 31.10, ssim: null}
