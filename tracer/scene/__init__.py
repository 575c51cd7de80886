"""Scene: JSON -> SceneDesc (parse) -> host tables + BVH (build) -> Dr.Jit arrays (upload)."""
from .desc import SceneDesc  # noqa: F401  (re-exported)
from .features import Features  # noqa: F401  (re-exported)
from .parse import keep_aspect, parse_scene_dict, parse_scene_file
from .build import build_host_scene
from .upload import Scene


def load_scene(path, camera_relative=True, **overrides):
    """Load, validate and upload a scene file. Raises tracer.SceneError on bad input.

    overrides : width, height (camera), rendermode, nbounces, validated like
    the file's own values (e.g. ``load_scene(p, width=64, height=48)``); a
    width or height alone keeps the file's aspect.
    camera_relative : store positions relative to the camera (the default;
    False keeps world coordinates, to measure what it buys: docs/design.md,
    "Numerical robustness").
    """
    from ..llvm import check_llvm
    from ..types import T
    check_llvm()
    d = T().double
    return Scene(build_host_scene(parse_scene_file(path, overrides, double=d), d, camera_relative))


def scene_from_dict(data, file="<dict>", scene_dir=None, camera_relative=True):
    """Like load_scene, from an already-decoded JSON dict."""
    from ..llvm import check_llvm
    from ..types import T
    check_llvm()
    d = T().double
    return Scene(build_host_scene(parse_scene_dict(data, file=file, scene_dir=scene_dir, double=d),
                                  d, camera_relative))


def image_size(path, width=None, height=None):
    """(width, height) for scene file `path`: the ones given, and for one
    given alone the other by the file's aspect (a width alone must not keep
    the file's height: the view would be cropped); neither: the file's."""
    cam = parse_scene_file(path).camera          # its size only: nothing uploaded
    return keep_aspect(cam.width, cam.height, width, height)
