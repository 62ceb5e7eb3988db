"""Batched, differentiable multi-view geometry on torch tensors."""
