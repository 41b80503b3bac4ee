"""Data reduction (Sections 4-5): variance metrics, similarity, substitution index, reconstruction."""
