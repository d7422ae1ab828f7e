"""The shipped transformer checkpoint (transformer.pt) and its card (transformer.json)."""
