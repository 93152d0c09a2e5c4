# palm-train --config docs/configs/palm-thesis.yaml: the PALM robot of thesis ch. 5 as far as it
# gives it. §5.3 "Additional Training and Implementation Details": a window of 4 steps, latent
# dimension 4, "a recurrent network with six layers", base policy of hidden size 100; the
# supplement: 200 iterations of 19,200 transitions in 20 minibatches, 30 rounds each, learning
# rate 0.00005; c_KL 0.1 (Fig. 5.6's best). The encoder's width is not given for ch. 5 (§6.5's
# PALM robot: a 4-layer recurrent VAE of hidden 24: `--set enc_layers=4 --set enc_hidden=24`);
# 32 here. 19,200 = 32 envs x 600 steps (15 reacher episodes of 40 steps per env).
window: 4
latent_dim: 4
enc_layers: 6
enc_hidden: 32
c_kl: 0.1
ppo:
  hidden: [100, 100]
  lr: 5.0e-5
  num_envs: 32
  n_steps: 600
  minibatch_size: 960
  epochs: 30
  total_steps: 3840000
label: palm-thesis  # its rows in palm-eval / palm-table, apart from the default PALM's
