"""The study: tables across cells, figures, speed against error (SPEC section 7)."""
