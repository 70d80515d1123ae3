"""Bundled networks (plain torch, timm/torchvision parameter names) and the zoo."""
