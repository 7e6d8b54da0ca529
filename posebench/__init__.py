"""posebench: benchmark and evaluation harness for category-level 6D object pose estimation.

Nothing is imported eagerly: the scoring path must stay light and importable without torch.
"""
__version__ = "0.1.0"
