# The RIGID reacher case (issue 32; hrirobust.bench.rigid.KW): the 2-D assistive reacher with
# dynamics hold, where the robot must hold the human and carry it to a target it cannot see; the
# human can walk (0.03 m per unit action, effort c_p 0.5) but not do the task alone. A robot that
# does nothing earns clearly less than the co-optimised one, so a frontier can rank robots.
env: hrirobust/AssistiveReacher-v0
env_kwargs: {dynamics: hold, human_step: 0.03}
members:
  - {name: s0, params: {alpha_h: 0.5, k_h: 1.0}, c_p: 0.5, seed: 0}
