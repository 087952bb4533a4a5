"""The scene: what a run moves through, independent of any file format.

``formation`` (the formation graphs: desired positions q_i and the directed
edges of (13)), ``shapes`` (an obstacle as a core and a radius R; the core's
nearest point c(p)), ``obstacles`` (an obstacle's motion along its path) and
``forest`` (seeded placement of many obstacles).  Nothing here reads TOML or
imports :mod:`colswarm.config`: the schema builds these objects.
"""
