"""The paper's classical stack (planner, TVLQR, Sigma-Delta modulator, reference policy).

Not built yet: this is issue 3 of the tracker. Nothing here is importable beyond this package.
"""
