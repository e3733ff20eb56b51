"""Vibration-defect diagnosis of planed surfaces: Gaussian filter, EMD, PCA, competitive network."""
