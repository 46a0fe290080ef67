"""Per-shape geometry: from a mesh or point cloud file to a cached ``SpectralShape``.

Mesh I/O and checks, Laplacian + mass, eigenbasis, tangent-plane gradients, descriptors (HKS,
WKS, SHOT), geodesic distances and the on-disk operator cache; I/O is kept apart from the maths.
"""
