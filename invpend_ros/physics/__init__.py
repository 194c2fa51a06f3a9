"""The plant model.

the cart with N links (seed 000, eqs 2.1-2.7), its integration, geometry and URDF.
"""
