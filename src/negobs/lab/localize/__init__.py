"""Localisation evaluation and the thesis reproduction of chapter 4."""
