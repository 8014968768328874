"""The Blender worker script, shipped as package data (it runs under bpy, not imported)."""
