"""The learned judge of candidate circles at inference: which of an image's circles are fruit.

The image searches give many more circles than fruit, in an order that knows the edges alone. A
judge, fitted per bundle, says which are fruit: the logistic judge (:mod:`.logistic`) from a few
numbers per circle, the CNN judge (:mod:`.cnn`) from a crop around it, which it also moves onto
its fruit, with more candidates from a map of fruit centres (:mod:`.centres`). A bundle holds at
most one (:mod:`.files`). numpy and onnxruntime only; the fitting is :mod:`litchi_torch.training.judge`.
"""
