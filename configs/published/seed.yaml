# The seed study's own published numbers (mean test PSNR on its scenes, its protocol): not
# NeRF-synthetic per scene, so compare orderings only. Read by nvsbench.bench.stats.published for the
# report's "seed's linear + square study" table.
study: seed
label: the seed's linear + square study
protocol: "the seed's own scenes and evaluation; ours are generated Lego-like meshes, 64x64, white background"
models:
  nerf: {label: "Orig NeRF (simplified)", psnr: 27.46}
  nerf_square: {label: "+ square activation", psnr: 27.82}
  fourier_square: {label: "Fourier features + square activation", psnr: 26.69}
  fourier15: {label: "non-spatial, 15 features", psnr: 29.04}
  ours_grid: {label: "spatial progressive upsampling", psnr: 29.34}
