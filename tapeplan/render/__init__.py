"""render — pictures: the 3D scene (GLB), its software-rendered PNG, and the plots of ``map
--plot`` and ``simulate --plot``.

Units: mm in scenes and plots (robot poses converted from m).  May import: base, ``geometry``,
``path``, ``robot``, ``formats``.
"""
