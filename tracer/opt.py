"""Gradient-descent optimizers over ``tracer.traverse()`` keys, used as ``mi.ad.Adam`` is::

    opt = tracer.opt.Adam(lr=0.02)
    opt[key] = params[key]               # plain numbers/lists or Dr.Jit values
    for it in range(n):
        params.update(opt)               # the optimizer's values reach the scene
        img = tracer.render(scene, integrator="singlepath", spp=8, seed=it)
        loss = dr.mean(dr.square(img.tensor.array - target.array))
        dr.backward(loss)
        opt.step()

:class:`Adam` and :class:`SGD` are Dr.Jit's own optimizers (``drjit.opt``,
which ``mi.ad.Adam`` and ``mi.ad.SGD`` are too: ``lr``, ``beta_1``,
``beta_2``, ``epsilon``, ``momentum``, ``nesterov``, ``mask_updates``,
``set_learning_rate``, ``reset``, ``keys``/``items``/``len``/``in``/``del``)
with what a scene's parameters need on top:

* ``opt[key] = v`` takes what ``params[key]`` returns (a number, a tuple of
  2 or 3) or a width-1 Dr.Jit value, checked by the scene file's rule for
  the key (``tracer.schema``; SceneError naming the key), and holds it as
  an opaque ``Float`` / ``Array2f`` / ``Array3f`` with gradients enabled. A
  texture key takes an (h, w, 3) float array or TensorXf of linear texels.
  Camera values, flags and keys no scene file has are refused here
  (TypeError / KeyError); keys this scene lacks are refused by
  ``params.update(opt)`` (KeyError naming the key).
* Re-assigning a key resets its state (moments, step count); its
  learning rate (``lr_per_key=``, ``set_learning_rate``) is kept.
* After every step each value is clamped to its rule's range, open bounds
  moved inside by ``tolerances.OPEN_BOUND_MARGIN`` and the bounds rounded
  inwards to the scene's precision, so ``params.update`` accepts every step:
  reflectivity in [0, 1], ka/kd/ks and colours in [0, max radiometric],
  refractive index in [1e-6, 100], radii and heights >= the minimum length,
  positions and vertices within the coordinate limit. (Relations between
  values, e.g. a triangle that folds flat, are not clamped; update() rejects them.)
* A key whose gradient is 0 everywhere (or not finite) in a step does not
  move, and its state does not advance; a key that gets no gradient at its
  first step is warned about once (a render with the Whitted integrator, or
  the key not reaching the loss). Non-finite gradient components count as 0
  (warned about once).
* Values are evaluated (opaque) after each step, so no step compiles a
  kernel after the first two (the step's own, and the render's).

:class:`Fit` takes whole steps (render, loss, backward, step) and replays
them from a recording where the values allow it (colours, coefficients,
intensities, the background, textures).
"""
import warnings
from collections.abc import Mapping

import drjit as dr
import drjit.opt
import numpy as np

from . import schema
from . import tolerances as tol
from .scene import geoparams
from .scene.upload import device_array
from .types import T

FILE = "<optimizer>"


def bounds(key, double=False):
    """(lo, hi, shape) of key's values: the clamp range of each component
    (inside open bounds, rounded inwards to float32 unless `double`), and
    ``1``, ``2``, ``3`` (components) or ``"texture"``.
    KeyError for a name no scene file has; TypeError for values that are not
    continuous numbers (exposure, flags, directions)."""
    lim = tol.validation_limits(double)
    if key.endswith("." + geoparams.TEXTURE):
        return _inward(0.0, lim.max_radiometric, double) + ("texture",)
    name = schema.rule_name(key)
    rule = schema.RULES.get(name)
    # (shapes.<name>. / lights.<name>.: a named shape's or light's alias,
    # which params.update(opt) resolves)
    if rule is None or not key.startswith(("scene.", "camera.", "shapes.", "lights.")):
        raise KeyError(f"{key!r}: not a scene parameter (no scene file value is called {name!r})")
    if key == "camera.exposure":
        from .diff.gradients import EXPOSURE
        raise TypeError(f"{key}: takes plain numbers, so an optimizer cannot fit it: {EXPOSURE[4:]}")
    if rule.type not in ("number", "vector", "scale"):
        raise TypeError(f"{key}: a {rule.type} value, not a number or vector an optimizer can step")
    lo = -np.inf if rule.lo is None else float(rule.lo)
    hi = np.inf if rule.hi is None else float(rule.hi)
    # the precision's bound of the kind of value (a length's lower one is > 0
    # already, so a radius of a tiny scene keeps its scale: no margin there)
    k_lo, k_hi = {"coord": (-lim.max_coord, lim.max_coord),
                  "length": (lim.min_length, lim.max_coord),
                  "radiometric": (-np.inf, lim.max_radiometric)}.get(rule.kind, (-np.inf, np.inf))
    if rule.lo_open and not k_lo > lo:
        lo += tol.OPEN_BOUND_MARGIN * max(1.0, abs(lo))
    if rule.hi_open and not k_hi < hi:
        hi -= tol.OPEN_BOUND_MARGIN * max(1.0, abs(hi))
    lo, hi = max(lo, k_lo), min(hi, k_hi)
    # (a mesh's scale steps as a 3-vector; a step onto 0 is params.update's to reject)
    n = rule.n if rule.type == "vector" else 3 if rule.type == "scale" else 1
    return _inward(lo, hi, double) + (n,)


def _inward(lo, hi, double):
    """lo, hi as the device stores them, rounded inwards (float32(1e-9) is
    below 1e-9, which the length rule would reject)."""
    if double or not (np.isfinite(lo) or np.isfinite(hi)):
        return float(lo), float(hi)
    f = np.float32
    l, h = f(lo), f(hi)
    if float(l) < lo:            # compared in float64 (numpy 2 would compare in float32)
        l = np.nextafter(l, f(np.inf))
    if float(h) > hi:
        h = np.nextafter(h, f(-np.inf))
    return float(l), float(h)


def _learning_rate(lr, what="lr"):
    if isinstance(lr, dr.ArrayBase) or lr is None:
        return lr
    if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not lr >= 0:
        raise ValueError(f"{what} must be a number >= 0, got {lr!r}")
    return float(lr)


class _SceneOptimizer:
    """What Adam and SGD add to drjit.opt's optimizers (see the module's docstring)."""

    def __init__(self, lr, params=None, *, lr_per_key=None, **kwargs):
        self._key_lr = {k: _learning_rate(v, f"lr_per_key[{k!r}]")
                        for k, v in (lr_per_key or {}).items()}
        self._bounds = {}         # key -> (lo, hi, shape)
        self._stepped = set()     # keys that have had their first step
        self._warned = set()      # (reason, key) warned about
        super().__init__(_learning_rate(lr), params, **kwargs)

    # --- values ---

    def __setitem__(self, key, value):
        t = T()
        lo, hi, shape = bounds(key, t.double)
        value = _texture(key, value, t) if shape == "texture" else _vector(key, value, shape, t)
        super().__setitem__(key, value)
        self._bounds[key] = lo, hi, shape
        self.reset(key)           # a new value: its moments and step count start anew

    def __delitem__(self, key):
        super().__delitem__(key)
        del self._bounds[key]

    def _reset(self, key, value, promoted):
        super()._reset(key, value, promoted)
        value, promoted, _, extra = self.state[key]
        dr.make_opaque(extra)     # Adam's step count starts as a literal 0
        self.state[key] = value, promoted, self._key_lr.get(key), extra

    # --- learning rates ---

    def set_learning_rate(self, value=None, /, **kwargs):
        """``set_learning_rate(0.01)``: the default; ``set_learning_rate({key: lr})``
        or ``set_learning_rate(key=lr)``: one key's (None: back to the default).
        A key's rate is kept when the key is re-assigned. KeyError for a key
        the optimizer does not hold."""
        per_key = dict(value) if isinstance(value, Mapping) else {}
        per_key.update(kwargs)
        if value is not None and not isinstance(value, Mapping):
            self.lr = _learning_rate(value)
        for k, lr in per_key.items():
            if k not in self.state:
                raise KeyError(f"{k!r}: the optimizer holds no such key "
                               f"(it holds {', '.join(self.state) or 'none'})")
            lr = _learning_rate(lr, f"learning rate of {k!r}")
            if lr is None:
                self._key_lr.pop(k, None)
            else:
                self._key_lr[k] = lr
            self.state[k] = (*self.state[k][:2], lr, *self.state[k][3:])

    # --- the step ---

    def step(self):
        """One step of every key that received a gradient, then the clamp.
        Reads each key's gradient on the host (a few numbers) to skip the
        keys that got none."""
        state = dict(self.state)
        still = set()
        for k, (value, *_) in state.items():
            g = dr.grad(value)
            g_np = np.asarray(g.numpy(), dtype=np.float64)
            finite = np.isfinite(g_np)
            if not finite.all():
                self._warn("nonfinite", k, f"{k}: non-finite gradient components "
                                           f"(NaN or inf) were taken as 0")
                dr.set_grad(value, dr.select(dr.isfinite(g), g, 0))
            if not np.any(g_np[finite] != 0):
                still.add(k)
                dr.clear_grad(value)
                if k not in self._stepped:
                    self._warn("nograd", k, f"{k} got no gradient at its first step, so it does "
                                            f"not move: render with integrator='singlepath' "
                                            f"(the Whitted tree differentiates only colours and "
                                            f"intensities, in forward mode), call "
                                            f"params.update(opt) before the render and "
                                            f"dr.backward(loss) before opt.step()")
            self._stepped.add(k)
        self.state = {k: s for k, s in state.items() if k not in still}
        super().step(eval=False)
        stepped = self.state
        self.state = {}
        for k, s in state.items():
            if k in still:
                self.state[k] = s
                continue
            value, promoted, lr, extra = stepped[k]
            lo, hi, _ = self._bounds[k]
            value = dr.clip(dr.detach(value), lo, hi)
            dr.enable_grad(value)
            self.state[k] = value, promoted, lr, extra
        dr.eval(self.state)
        for value, _, _, extra in self.state.values():
            dr.make_opaque(value, extra)

    def _warn(self, reason, key, msg):
        if (reason, key) not in self._warned:
            self._warned.add((reason, key))
            warnings.warn(f"tracer.opt: {msg}", RuntimeWarning, stacklevel=3)


def _vector(key, value, n, t):
    """A number or n-vector (plain or a width-1 Dr.Jit value), checked by the
    key's rule, as a fresh Float / Array2f / Array3f (made from Python floats:
    a width-1 array from numpy changes kernel hashes, DRJIT_NOTES section 11)."""
    if dr.is_array_v(value):
        if dr.width(value) != 1:
            raise ValueError(f"{key}: expected one value (a width-1 Dr.Jit array), "
                             f"got width {dr.width(value)}")
        a = np.asarray(dr.detach(value).numpy(), dtype=np.float64).reshape(-1)
        value = float(a[0]) if a.size == 1 else a.tolist()
    elif isinstance(value, np.ndarray):
        value = value.tolist()
    v = schema.check(schema.Reader(FILE, double=t.double), key, value)
    if n == 1:
        return t.Float(float(v))
    return (t.Array2f if n == 2 else t.Array3f)(*(float(x) for x in v))


def _texture(key, value, t):
    """An (h, w, 3) float array or TensorXf of linear texels, checked like
    params' texture values, as a TensorXf."""
    if isinstance(value, np.ndarray) and value.dtype == np.uint8:
        raise TypeError(f"{key}: 8-bit texels are not continuous; give float texels in [0, 1]")
    if not (dr.is_array_v(value) or isinstance(value, np.ndarray)):
        raise TypeError(f"{key}: an optimizer takes an (h, w, 3) float array or TensorXf, "
                        f"got {type(value).__name__}")
    if isinstance(value, np.ndarray):
        geoparams.load_texture_value(key, value)          # shape and range
        a = np.ascontiguousarray(value, dtype=np.float64 if t.double else np.float32)
        value = t.TensorXf(device_array(t.Float, a), a.shape)
    else:
        geoparams.load_texture_value(key, value)
        value = t.TensorXf(value)
    return value


class Adam(_SceneOptimizer, drjit.opt.Adam):
    """Adam (Kingma and Ba) over traverse() keys: ``Adam(lr, params=None, *,
    lr_per_key=None, beta_1=0.9, beta_2=0.999, epsilon=1e-8,
    mask_updates=False, uniform=False, amsgrad=False)``.

    lr : the default learning rate (a step moves a value by about lr);
    lr_per_key : {key: lr} for keys that need another (kept when a key is
    re-assigned; ``set_learning_rate`` changes either later).
    params : {key: value} to register at once. The rest is drjit.opt.Adam's.
    """


class SGD(_SceneOptimizer, drjit.opt.SGD):
    """Gradient descent with optional momentum over traverse() keys:
    ``SGD(lr, params=None, *, lr_per_key=None, momentum=0.0, nesterov=False,
    mask_updates=False)``: v = momentum v + g, value -= lr v (torch.optim.SGD's rule).
    """


def plot_history(path, losses, values, value_label, title, truth=None, legend="upper right"):
    """A fit's loss (log scale) and one value per step (second axis), with
    the true value as a dotted line if given, written to `path` (matplotlib)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(losses, label="image MSE")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax2 = ax.twinx()
    ax2.plot(values, color="C1", label=value_label)
    if truth is not None:
        ax2.axhline(truth, color="C1", linestyle=":", label=f"true {value_label}")
    ax2.set_ylabel(value_label)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc=legend)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


class Fit:
    """Gradient steps of an optimizer's values on a scene, each step a
    replayed recording where it can be (``dr.freeze``)::

        opt = tracer.opt.Adam(lr=0.05)
        opt["scene.shapes[1].material.diffusecolor"] = (0.5, 0.5, 0.5)
        mse = lambda img, ref: dr.mean(dr.square(img.array - ref.array), axis=None)
        fit = tracer.opt.Fit(scene, opt, mse, spp=8)
        for it in range(100):
            loss = fit.step(it, target.tensor)       # render, loss, backward, opt.step()

    A step is what the plain loop does: ``params.update(opt)``, a
    single-path render of `spp` samples with `seed`, ``loss(image, *args)``
    (image: the (H, W, 3) tensor, ``render(...).tensor``), backward() and
    ``opt.step()``. Where every value's derivative is the shading's alone
    (material colours and coefficients other than the refractive index,
    light intensities, the background colour) or a texture's texels, the
    render, the loss and its backpropagation replay a recording: a step
    then costs its kernels and about a millisecond, not the tens of
    milliseconds of tracing them in Python
    (``examples/bench/bench_launch.py``). A light's position replays the
    same recording for the shading's derivative and its image's gradient
    dL/dimage; the shadow boundaries' edge term (sampled on the host) is
    traced each step and backpropagated with that gradient. Values with
    other edge terms (geometry, the camera, refractive indices) take the
    plain loop; ``fit.recorded`` and ``fit.reason`` say which ran and why. The
    gradients are the plain loop's (the same kernels, up to the order of a
    reduction's sums). (A loss over a TensorXf reduces along its first axis
    unless told ``axis=None``, as above.)

    decorrelate : two renders a step (seeds 2 seed and 2 seed + 1), the
    loss seeing the first's values with the second's derivatives
    (``tracer.renderer.render.decorrelated``): the gradient of a squared
    error of one noisy render also holds the derivative of its variance,
    which pulls a fit off at few samples; twice the kernels a step.

    loss : Dr.Jit operations only (a recording cannot read values back);
    anything it uses besides the image comes in through ``step``'s `args`
    (Dr.Jit values: a recording takes no values from a closure, and a loss
    that reads one is a ValueError saying so). Should a recording fail for
    another reason, or not apply (the scene holding gradients, more pixels
    than pass_lanes), the steps take the plain loop from then on
    (``fit.reason`` says why). The scene's values follow the optimizer's
    at each step (``params.update`` with plain numbers: the compiled
    features follow them too), so after the last step the scene holds the
    values of the step before it; call ``fit.finish()`` for the last ones.
    """

    def __init__(self, scene, opt, loss, spp=8, *, decorrelate=False, edge_samples=None,
                 min_weight=None):
        from .params import traverse
        from .renderer.render import as_scene
        if not isinstance(opt, _SceneOptimizer):
            raise TypeError(f"tracer.opt.Fit: expected a tracer.opt optimizer, got "
                            f"{type(opt).__name__}")
        if not callable(loss):
            raise TypeError(f"tracer.opt.Fit: loss must be a function of the image, got "
                            f"{type(loss).__name__}")
        self.scene = as_scene(scene, "tracer.opt.Fit")
        self.params = traverse(self.scene)
        self.opt, self.loss = opt, loss
        self.spp = schema.check_arg("spp", spp)
        if not isinstance(decorrelate, bool):
            raise TypeError(f"tracer.opt.Fit: decorrelate must be True or False, got "
                            f"{decorrelate!r}")
        self.decorrelate = decorrelate
        self.edge_samples, self.min_weight = edge_samples, min_weight
        self.recorded = False       # whether the last step replayed (or made) a recording
        self.reason = None          # why it did not
        self._failed = None         # why a recording failed (not tried again)

    def step(self, seed=0, *args):
        """One step (see the class); returns the loss (a width-1 Dr.Jit Float)."""
        from .params import recorded_attach, recorded_edge_keys, relative_value
        from .renderer.render import edge_term_image, recorded_gradients, step_image
        from .renderer.render import render as render_
        opt, params = self.opt, self.params
        seed = schema.check_arg("seed", seed)
        canon = {params.canonical(k): k for k in opt.keys()}
        attach, why = recorded_attach(list(canon))
        edges = recorded_edge_keys(list(canon)) if attach is not None else []
        out = None
        if self._failed is not None:
            attach, why = None, self._failed
        if attach is not None:
            # the scene follows the values as plain numbers (its host copies
            # and compiled features), and the recording takes them again with
            # gradients enabled
            plain = {k: np.asarray(dr.detach(opt[k]).numpy())      # (h, w, 3) texels
                     if c.endswith("." + geoparams.TEXTURE) else geoparams.plain_value(k, opt[k])
                     for c, k in canon.items()}
            params.update(plain)
            values = {c: relative_value(self.scene, c, dr.detach(opt[k]))
                      for c, k in canon.items()}
            out, why = recorded_gradients(self.scene, attach, values, self.loss, args,
                                          spp=self.spp, seed=seed, min_weight=self.min_weight,
                                          decorrelate=self.decorrelate, adjoint=bool(edges))
        if why is not None and why.startswith("gradients are enabled"):
            why = ("the scene holds Dr.Jit values with gradients (an earlier fit's: "
                   "params.detach() drops them)")
        if attach is not None and out is None:
            # (kept: the plain loop's own update leaves gradients in the scene)
            self._failed = why
        self.recorded, self.reason = out is not None, why
        if out is not None:
            loss, grads = out[0], out[1]
            for c, k in canon.items():
                dr.set_grad(opt[k], grads[c])
            if edges:
                # the shadow boundaries' term, traced as the plain loop
                # does, backpropagated with the recording's dL/dimage into
                # the optimizer's values (their gradients add up)
                # (of the render that carries the derivatives: with
                # decorrelate the second, seed 2 seed + 1, as step_image's)
                params.update(opt)
                s = 2 * seed + 1 if self.decorrelate else seed
                term = edge_term_image(self.scene, self.spp, s % 2**32, self.edge_samples,
                                       self.min_weight)
                if term is not None:
                    dr.backward(dr.sum(term.array * out[3]))
        else:
            params.update(opt)
            img = lambda s: render_(self.scene, self.spp, s % 2**32, integrator="singlepath",
                                    edge_samples=self.edge_samples,
                                    min_weight=self.min_weight).tensor
            loss = self.loss(step_image(img, seed, self.decorrelate), *args)
            dr.backward(loss)
        opt.step()
        return loss

    def finish(self):
        """Put the optimizer's current values into the scene as plain numbers
        (no gradients: the scene renders as any other)."""
        self.params.update(self.opt)
        self.params.detach()
