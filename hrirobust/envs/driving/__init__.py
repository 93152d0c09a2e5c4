"""The driving simulator of thesis ch. 4: a pure functional torch core (`core`), environment
distributions M_devel / M_deploy (`distributions`), top-down pictures (`render`) and the
gymnasium wrapper `hrirobust/Driving-v0` (`gym_env`)."""

REGISTRATIONS = [{
    "id": "hrirobust/Driving-v0",
    "entry_point": "hrirobust.envs.driving.gym_env:DrivingEnv",
    "max_episode_steps": 10,
}]
