"""Newton's method, elementwise, with one stopping rule: the harness's one
root finder (Kepler's equation in the eccentric anomaly, in universal
variables, and in the mean elements' anomaly all use it)."""

import numpy as np

#: A root is where its Newton step is below TOL (1 + |x|): the last bits of
#: a double (2.2e-16) times a few, so the returned x and x minus its step
#: agree to round-off, and what was evaluated at x is what the caller keeps.
TOL = 1e-15
#: Iterations before the solver gives up (every caller converges in under
#: 10 from its start; the bound only guards against a bad input).
MAX_ITERATIONS = 60
#: The round-off of a residual's evaluation, per unit of its terms'
#: magnitude: a residual under it is zero as far as the arithmetic can tell.
FLOOR = 8.0 * np.finfo(float).eps


def newton(x, evaluate, who, iterations=None, max_iterations=MAX_ITERATIONS, bracket=None):
    """The roots of ``evaluate``'s residual, elementwise.

    ``evaluate(x)`` returns ``(step, at_floor, values)``: the Newton step at
    x (residual over derivative), whether the residual is within the
    round-off of its own evaluation (a boolean array, or None), and a tuple
    of arrays computed on the way (sines, Stumpff functions) or ().

    Each step is taken, and an element is done once its step was below
    TOL (1 + |x|) or its residual within its round-off: after that its x
    is not moved again, so its root never depends on which other elements
    share the array. Returns ``(x, values, step)``: the roots, and for each
    element the ``values`` of the evaluation its last step came from and
    that step (so a caller can carry what it computed to the root, e.g.
    sin and cos to second order in the step). With ``iterations``: exactly
    that many steps, then ``(x, None, None)`` (a starter). RuntimeError
    naming ``who`` after ``max_iterations``.

    ``bracket``: ``(lo, hi)`` arrays that hold each root, of a residual
    that increases with x (Kepler's equation: its derivative 1 - e cos E is
    positive). The bracket shrinks to x at every evaluation by the sign of
    the step, and a Newton step that would leave it is replaced by its
    midpoint (a safeguarded Newton, as Numerical Recipes' rtsafe): from a
    start radians off, where plain Newton can cycle at high eccentricity,
    it still converges, at worst by halving the bracket each step (60
    halvings of a bracket 2 wide reach 2e-18). Where Newton's own steps
    stay inside, the iterates are plain Newton's.
    """
    if iterations is not None:
        for _ in range(iterations):
            x = x - evaluate(x)[0]
        return x, None, None
    done = kept = kept_step = None
    if bracket is not None:
        lo, hi = (np.array(b, dtype=float) for b in bracket)
    for _ in range(max_iterations):
        step, at_floor, values = evaluate(x)
        if bracket is not None:
            lo = np.where(step < 0, np.maximum(lo, x), lo)   # residual < 0: the root lies above x
            hi = np.where(step > 0, np.minimum(hi, x), hi)
            new_x = x - step
            outside = ~((new_x >= lo) & (new_x <= hi))
            if np.any(outside):
                step = np.where(outside, x - 0.5 * (lo + hi), step)
        x = x - step if done is None else np.where(done, x, x - step)
        conv = np.abs(step) < TOL * (1.0 + np.abs(x))
        if at_floor is not None:
            conv = conv | at_floor
        if done is None:
            done, kept, kept_step = conv, values, step
        else:
            new = conv & ~done
            kept = tuple(np.where(new, v, k) for v, k in zip(values, kept))
            kept_step = np.where(new, step, kept_step)
            done = done | conv
        if np.all(done):
            return x, kept, kept_step
    raise RuntimeError(f"{who}: Newton did not converge in {max_iterations} steps")
