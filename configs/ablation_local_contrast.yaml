# Ablation: the paper's constants (configs/paper.yaml defaults) with local contrast normalisation before the features.
features:
  illumination_norm: local_contrast   # sec. 5 (future work)
