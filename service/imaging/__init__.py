"""Images from tile results: assembly through the reconstruction filter, the final EXR, the PNG preview."""
