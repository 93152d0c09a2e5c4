description: >
  Thesis Fig. 5.6, the didactic experiment: PALM trained on reacher humans over the whole
  alpha_H range [-pi, pi] (every human of a palm-reacher population: its train and test splits),
  at c_KL 0, 0.1 and 1, and each model's latent space (a PCA of per-episode mean encodings,
  coloured by alpha_H). The thesis' picture: with c_KL 0.1 the humans lie on a ring ordered by
  alpha_H; without the KL the latents spread, with c_KL 1 they collapse towards the prior. Needs
  the population of recipes/palm-reacher.yaml (--set pop=DIR; it is read, not changed).
vars:
  out: runs/palm-didactic
  pop: runs/palm-reacher/pop
  steps: 300000
  num_envs: 32
  gamma: 0.95
  episodes: 10
  seed: 0
  c_kl: {ckl0: 0.0, ckl0.1: 0.1, ckl1: 1.0}
steps:
  - name: train
    foreach: {c_kl}
    run: >-
      hrirobust palm-train --population {pop!q} --split train,test --method palm --set c_kl={item}
      --steps {steps} --num-envs {num_envs} --set ppo.gamma={gamma} --seed {seed} --format json --out {out!q}/models/{key}
    outs: ["{out}/models/{key}"]
  - name: eval
    foreach: {c_kl}
    run: >-
      hrirobust palm-eval --model {out!q}/models/{key} --population {pop!q} --split train --episodes {episodes} --seed {seed} --format json --out {out!q}/eval/{key}-train.json &&
      hrirobust palm-eval --model {out!q}/models/{key} --population {pop!q} --split test --episodes {episodes} --seed {seed} --format json --out {out!q}/eval/{key}-test.json &&
      hrirobust palm-plot --eval {out!q}/eval/{key}-train.json --eval {out!q}/eval/{key}-test.json --title "PALM, c_KL {item}" --out {out!q}/latent-{key}.png
    deps: ["train@{key}"]
    outs: ["{out}/eval/{key}-train.json", "{out}/eval/{key}-test.json", "{out}/latent-{key}.png"]
