"""Compression (Section 9): LPCA and LPCA+, their cache, sampling maps, renders and the command."""
