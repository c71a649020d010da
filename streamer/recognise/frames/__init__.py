"""The ``frames`` feature set: per-frame features in a body frame, multi-stream Gaussian HMMs.

:mod:`.features` (causal per-frame features, one code path live and in training),
:mod:`.kernels` (numba emission / forward / forward-backward / Viterbi kernels),
:mod:`.train` (Baum-Welch with pooled variances, per-stream LDA, MMI), :mod:`.model`
(the trained parameters), :mod:`.recognizer` (Joints3D in, ActionLabels out), :mod:`.decoder`
(its online grammar-HMM decoder; mirrored chain copies for either-hand models).
"""
