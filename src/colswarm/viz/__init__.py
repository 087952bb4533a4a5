"""Pictures of runs: off-screen frames and MP4 (``render``, ``video``), the field
underlay (``underlay``), the live window (``viewer``) and the paper's figures
(``plots``)."""
