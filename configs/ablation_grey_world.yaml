# Ablation: the paper's constants (configs/paper.yaml defaults) with grey-world white balance before the features.
features:
  illumination_norm: grey_world   # sec. 5 (future work)
