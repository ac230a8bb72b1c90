"""Files and devices: atomic writes, checksums, device meshes."""
