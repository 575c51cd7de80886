"""The boundary derivatives: edge, shadow-edge and chain-edge terms, and the
table of what each value gets (gradients.SUPPORT)."""
