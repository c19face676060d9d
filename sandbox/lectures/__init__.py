"""Tools for lectures: the lecture's claims about integrators as tables, plots and videos.

- :mod:`.stability`: the largest stable ``dt`` of each integrator, by bisection;
- :mod:`.common`: one simulation per integrator of a scene, the integrator list of the commands.

The command line (``cloth-sandbox stability``, ...) is in :mod:`.commands`.
"""
