"""Fresh Newton matrices for Drake's implicit integrators, from the per-step monitor.

Drake's implicit integrators (radau3, radau1, implicit_euler) keep one Jacobian for as long as
Newton converges, and in a new step first reuse the iteration matrix factored for an *older*
step size (Drake's ``ImplicitIntegrator::MaybeFreshenMatrices``, trial 1).  With error control
changing the step every step, the matrix soon belongs to a step size several times off; Newton
then still "converges" (its test is relative to the accuracy, not to the step), but slowly and
loosely, and the error estimate (radau3: the difference to an implicit trapezoid step) becomes
iteration noise that error control answers by shrinking the step.  At max step 0.3 s a scenario-2
Monte Carlo draw (``certified-uncertain-rigorous``, seed 1026) collapsed that way to 2e-5 s
steps on a smooth solution (docs/numerics.md).  pydrake binds neither the reuse switch nor the
Jacobian scheme, but ``IntegratorBase.Reset`` drops the Jacobian and the factorization:
:class:`MatrixRefresh` resets the integrator every ``every`` steps (and re-applies the settings
that ``Reset`` clears), so the next step computes a Jacobian at its own state and factors the
iteration matrix for its own step size.  Its cost is one Jacobian (n + 1 evaluations, forward
differences) per ``every`` steps.  It never cuts a step; the step after a reset starts from the
largest of the last three step sizes (so a step cut short by an event does not shrink it), and
error control goes on from there.
"""

#: The integration schemes whose integrators are Drake ImplicitIntegrators.
IMPLICIT = ("radau1", "radau3", "implicit_euler", "velocity_implicit_euler")

#: Steps between two refreshes (swept with 20 and 50 in docs/numerics.md: both end the collapse;
#: at 50 the Jacobians cost ≈ 0.26 evaluations per step).
EVERY = 50


class MatrixRefresh:
    """Reset the simulator's implicit integrator every ``every`` steps (module docstring), keeping
    its settings and adding up its step and evaluation counts across the resets (``steps()``,
    ``evaluations()``).  For an explicit scheme it only counts."""

    def __init__(self, simulator, scheme: str, every: int = EVERY):
        self.simulator = simulator
        self.every = int(every) if scheme in IMPLICIT else 0
        integrator = simulator.get_integrator()
        self.max_step = integrator.get_maximum_step_size()
        self.min_step = integrator.get_requested_minimum_step_size()
        self.throw = integrator.get_throw_on_minimum_step_size_violation()
        self.accuracy = integrator.get_target_accuracy()
        self.fixed = integrator.get_fixed_step_mode()
        self.done_steps = 0          # counts of the integrators before the last reset
        self.done_evaluations = 0
        self.refreshes = 0
        self._last_t = None
        self._recent = [0.0, 0.0, 0.0]
        self._since = 0

    def after_step(self, t: float) -> None:
        """Called by the monitor after each step (at time t)."""
        if self._last_t is not None and t > self._last_t:
            self._recent = [self._recent[1], self._recent[2], t - self._last_t]
            self._since += 1
        self._last_t = t
        if not self.every or self.fixed or self._since < self.every:
            return
        integrator = self.simulator.get_mutable_integrator()
        self.done_steps += integrator.get_num_steps_taken()
        self.done_evaluations += integrator.get_num_derivative_evaluations()
        integrator.Reset()
        integrator.set_maximum_step_size(self.max_step)
        integrator.set_requested_minimum_step_size(self.min_step)
        integrator.set_throw_on_minimum_step_size_violation(self.throw)
        integrator.set_target_accuracy(self.accuracy)
        integrator.request_initial_step_size_target(min(max(self._recent), self.max_step))
        integrator.Initialize()
        self.refreshes += 1
        self._since = 0

    def steps(self) -> int:
        """Integrator steps taken in the whole run."""
        return self.done_steps + self.simulator.get_integrator().get_num_steps_taken()

    def evaluations(self) -> int:
        """Derivative evaluations of the whole run (the Jacobians' included)."""
        return self.done_evaluations + self.simulator.get_integrator().get_num_derivative_evaluations()
