"""A bare GGUI export loop as a process of its own: the baseline of ``render_rate.py``'s whole command.

    python benchmarks/bare_render.py PICTURE.npz FRAMES WxH

Imports only numpy and Taichi, initialises Taichi on the CPU, makes the picture's
fields from the ``.npz`` that ``render_rate.StaticPicture.save`` wrote (the
scene's first frame: triangles, normals, colours, pins, camera and lights), opens
an off-screen window of the given size and draws and reads back ``FRAMES``
frames, as many as the export draws. What a process that only
renders and reads back costs, start-up included: no scene file, no simulation,
no conversion, no encoding.
"""

import os
import sys

os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")

import numpy as np  # noqa: E402
import taichi as ti  # noqa: E402


def field(data):
    out = ti.Vector.field(3, ti.f32, max(len(data), 1))
    if len(data):
        out.from_numpy(data.astype(np.float32))
    return out


def main(path, frames, size):
    had_ini = os.path.exists("imgui.ini")  # GGUI leaves one in the current folder: not ours to leave
    ti.init(arch=ti.cpu, default_fp=ti.f32, log_level=ti.WARN)
    picture = np.load(path)
    pos, normal, colour, pinned = (field(picture[key]) for key in ("pos", "normal", "colour", "pinned"))
    count, n_pinned = len(picture["pos"]), len(picture["pinned"])
    eye, target, up = (tuple(float(c) for c in picture[key]) for key in ("eye", "target", "up"))
    window = ti.ui.Window("bare", size, vsync=False, show_window=False, pos=(0, 0))
    canvas, scene, camera = window.get_canvas(), window.get_scene(), ti.ui.Camera()
    for _ in range(frames):
        camera.position(*eye)
        camera.lookat(*target)
        camera.up(*up)
        camera.fov(float(picture["fov"]))
        scene.set_camera(camera)
        scene.ambient_light(tuple(float(c) for c in picture["ambient"]))
        for light, colour_of in zip(picture["lights"], picture["light_colours"]):
            scene.point_light(pos=tuple(float(c) for c in light), color=tuple(float(c) for c in colour_of))
        if count:
            scene.mesh(pos, normals=normal, per_vertex_color=colour, two_sided=True)
        if n_pinned:
            scene.particles(pinned, radius=float(picture["radius"]), color=tuple(picture["pin_colour"]),
                            index_count=n_pinned)
        canvas.set_background_color(tuple(float(c) for c in picture["background"]))
        canvas.scene(scene)
        window.get_image_buffer_as_numpy()
    window.destroy()
    if not had_ini and os.path.exists("imgui.ini"):
        os.unlink("imgui.ini")


if __name__ == "__main__":
    width, height = (int(v) for v in sys.argv[3].split("x"))
    main(sys.argv[1], int(sys.argv[2]), (width, height))
