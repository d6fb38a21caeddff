"""TensorBoard logging of runs and episodes (:mod:`tblog`): per-step tags live on the eager engine,
replayed from the recorded arrays after a kernel run.
"""
