"""Pipelines that chain the library's stages (generate -> train -> evaluate): the side-by-side
benchmark and the offline demo. Each stage lives in its own package; these only drive them."""
