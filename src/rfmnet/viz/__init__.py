"""Figures, rendered off-screen: evaluation plots and color-transfer pictures of maps."""
