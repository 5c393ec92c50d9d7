"""The four classifiers of section 2.4.2 as tensor ops, their bank, and their fusion (section 2.4.3).

Every classifier maps standardised features ``(B, 10, h, w)`` to a fruit probability ``(B, 1, h, w)``
(see :mod:`.base`). :data:`CLASSIFIERS` lists them in the paper's order, which is also the channel
order of :class:`ClassifierBank`'s ``(B, 4, h, w)`` output: bayes, knn, bp, svm.

End-to-end fine-tuning: the trainable tensors are ``ClassifierBank.finetune_parameters()`` (BP net
and SVM) and ``LearnedFusion.finetune_parameters()``; Bayes and kNN hold buffers only.
"""

from __future__ import annotations

from litchi_torch.classifiers.bank import ClassifierBank
from litchi_torch.classifiers.base import (
    CLASSIFIERS,
    NUM_FEATURES,
    Classifier,
    check_training_data,
    create_classifier,
    load_classifier,
    register_classifier,
)
from litchi_torch.classifiers.bayes import NaiveBayes
from litchi_torch.classifiers.fusion import FUSIONS, LearnedFusion, OrFusion, VoteFusion, make_fusion
from litchi_torch.classifiers.knn import CosineKNN
from litchi_torch.classifiers.mlp import BPNet
from litchi_torch.classifiers.svm import LinearSVM

__all__ = [
    "CLASSIFIERS",
    "NUM_FEATURES",
    "Classifier",
    "ClassifierBank",
    "NaiveBayes",
    "CosineKNN",
    "BPNet",
    "LinearSVM",
    "FUSIONS",
    "OrFusion",
    "VoteFusion",
    "LearnedFusion",
    "make_fusion",
    "check_training_data",
    "create_classifier",
    "load_classifier",
    "register_classifier",
]
