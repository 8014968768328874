"""The bundled stuff texture library, shipped as package data."""
