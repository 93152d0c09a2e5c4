description: >
  Thesis ch. 3 on hrirobust/Reacher-v0: expert (PPO on the true reward) -> L preference set
  (324 training trajectories, 52,326 oracle pairs; 60 + 60 held out) -> Bradley-Terry rewards on
  the full and the causal feature view, and on a stochastic teacher's labels (beta = 1) ->
  PREF policies (PPO on each learned reward) -> evaluation against GT (the expert): accuracy,
  learned and true returns, success, EPIC to the true reward on the reward-learning and the RL
  distributions, discriminator KL, saliency maps -> a Table 3.1-shaped markdown table.
  Budget: {steps} PPO steps per policy (thesis: 1M SAC steps); 4 policies (expert + 3 PREF).
  On the 2-core dev machine one 1M-step Reacher run takes about 4-8 minutes.
  The thesis' Feeding row: --set env=hrirobust/FeedingStaticHuman-v0 --set reward_lr=1e-3
  --set reward_wd=1e-5 (Itch Scratching: env=hrirobust/ItchScratchingStaticHuman-v0, reward_wd=1e-3,
  whose true reward has no closed form on the features, so its EPIC-to-true step fails; the
  other steps run).
vars:
  out: runs/causal-confusion
  env: hrirobust/Reacher-v0
  steps: 1000000
  seed: 0
  episodes: 100
  # Bradley-Terry fit (REFERENCE.md: Reacher lr 1e-2 / wd 1e-4; Feeding 1e-3 / 1e-5; Itch 1e-3 / 1e-3)
  reward_lr: 1e-2
  reward_wd: 1e-4
steps:
  - name: expert
    run: hrirobust policy-train --env {env!q} --reward true --steps {steps} --seed {seed} --fresh --out {out!q}/expert
    outs: ["{out}/expert"]

  - name: prefs-oracle
    run: hrirobust prefs-generate --env {env!q} --policy {out!q}/expert --size L --teacher oracle --seed {seed} --out {out!q}/prefs-oracle
    deps: [expert]
    outs: ["{out}/prefs-oracle"]
  # same seed, so the same trajectories: only the labels differ (Fig. 3.12)
  - name: prefs-stochastic
    run: hrirobust prefs-generate --env {env!q} --policy {out!q}/expert --size L --teacher stochastic --beta 1 --seed {seed} --out {out!q}/prefs-stochastic
    deps: [expert]
    outs: ["{out}/prefs-stochastic"]

  - name: reward-full
    run: hrirobust reward-fit --prefs {out!q}/prefs-oracle --features full --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed {seed} --out {out!q}/reward-full
    deps: [prefs-oracle]
    outs: ["{out}/reward-full"]
  - name: reward-causal
    run: hrirobust reward-fit --prefs {out!q}/prefs-oracle --features causal --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed {seed} --out {out!q}/reward-causal
    deps: [prefs-oracle]
    outs: ["{out}/reward-causal"]
  - name: reward-stochastic
    run: hrirobust reward-fit --prefs {out!q}/prefs-stochastic --features full --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed {seed} --out {out!q}/reward-stochastic
    deps: [prefs-stochastic]
    outs: ["{out}/reward-stochastic"]

  - name: pref-full
    run: hrirobust policy-train --env {env!q} --reward {out!q}/reward-full --steps {steps} --seed {seed} --fresh --out {out!q}/pref-full
    deps: [reward-full]
    outs: ["{out}/pref-full"]
  - name: pref-causal
    run: hrirobust policy-train --env {env!q} --reward {out!q}/reward-causal --steps {steps} --seed {seed} --fresh --out {out!q}/pref-causal
    deps: [reward-causal]
    outs: ["{out}/pref-causal"]
  - name: pref-stochastic
    run: hrirobust policy-train --env {env!q} --reward {out!q}/reward-stochastic --steps {steps} --seed {seed} --fresh --out {out!q}/pref-stochastic
    deps: [reward-stochastic]
    outs: ["{out}/pref-stochastic"]

  # per learned reward: returns of PREF and GT, EPIC on RewL / RL, KL(RewL, RL), saliency
  - name: eval-full
    run: >-
      hrirobust reward-eval returns --reward {out!q}/reward-full --trajectories {out!q}/pref-full --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/full-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-full --reward true --coverage {out!q}/prefs-oracle --coverage {out!q}/pref-full --episodes {episodes} --seed {seed} --out {out!q}/eval/full-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-full --trajectories {out!q}/prefs-oracle --trajectories {out!q}/pref-full --episodes 50 --seed {seed} --out {out!q}/eval/full-kl &&
      hrirobust reward-eval saliency --reward {out!q}/reward-full --trajectories {out!q}/pref-full --episodes 1 --seed {seed} --out {out!q}/eval/full-saliency
    deps: [pref-full, expert, prefs-oracle]
    outs: ["{out}/eval/full-returns", "{out}/eval/full-epic", "{out}/eval/full-kl", "{out}/eval/full-saliency"]
  - name: eval-causal
    run: >-
      hrirobust reward-eval returns --reward {out!q}/reward-causal --trajectories {out!q}/pref-causal --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/causal-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-causal --reward true --coverage {out!q}/prefs-oracle --coverage {out!q}/pref-causal --episodes {episodes} --seed {seed} --out {out!q}/eval/causal-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-causal --trajectories {out!q}/prefs-oracle --trajectories {out!q}/pref-causal --episodes 50 --seed {seed} --out {out!q}/eval/causal-kl &&
      hrirobust reward-eval saliency --reward {out!q}/reward-causal --trajectories {out!q}/pref-causal --episodes 1 --seed {seed} --out {out!q}/eval/causal-saliency
    deps: [pref-causal, expert, prefs-oracle]
    outs: ["{out}/eval/causal-returns", "{out}/eval/causal-epic", "{out}/eval/causal-kl", "{out}/eval/causal-saliency"]
  - name: eval-stochastic
    run: >-
      hrirobust reward-eval returns --reward {out!q}/reward-stochastic --trajectories {out!q}/pref-stochastic --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-stochastic --reward true --coverage {out!q}/prefs-stochastic --coverage {out!q}/pref-stochastic --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-stochastic --trajectories {out!q}/prefs-stochastic --trajectories {out!q}/pref-stochastic --episodes 50 --seed {seed} --out {out!q}/eval/stochastic-kl
    deps: [pref-stochastic, expert, prefs-stochastic]
    outs: ["{out}/eval/stochastic-returns", "{out}/eval/stochastic-epic", "{out}/eval/stochastic-kl"]

  - name: table
    run: hrirobust reward-table --eval {out!q}/eval --out {out!q}/table.md
    deps: [eval-full, eval-causal, eval-stochastic]
    outs: ["{out}/table.md"]
