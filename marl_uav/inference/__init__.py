"""Cooperative inference pipeline: the logit table contract (numpy), and (torch, imported
lazily) datasets, the split ResNet-18, compression and the table builder."""
