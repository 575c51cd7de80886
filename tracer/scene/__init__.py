"""Scene: JSON -> SceneDesc (parse) -> host tables + BVH (build) -> Dr.Jit arrays (upload)."""
from .desc import SceneDesc
from .features import Features
from .parse import parse_scene_dict, parse_scene_file
from .build import build_host_scene
from .upload import Scene


def load_scene(path):
    """Load, validate and upload a scene file. Raises tracer.SceneError on bad input."""
    from ..llvm import check_llvm
    check_llvm()
    return Scene(build_host_scene(parse_scene_file(path)))


def scene_from_dict(data, file="<dict>", scene_dir=None):
    """Like load_scene, from an already-decoded JSON dict."""
    from ..llvm import check_llvm
    check_llvm()
    return Scene(build_host_scene(parse_scene_dict(data, file=file, scene_dir=scene_dir)))
