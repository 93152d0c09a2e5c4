description: >
  Thesis ch. 3 (Table 3.1, Figs. 3.6a and 3.12) on {env}: expert (PPO on the true reward; also GT)
  -> L preference set (324 training trajectories, 52,326 oracle pairs; 60 + 60 held out) and the
  same trajectories labelled by a stochastic teacher (beta 1) -> Bradley-Terry rewards on the full
  and the causal feature view and on the stochastic labels, each fitted two ways and with 3 seeds
  (the thesis averages 3): "thesis" = the papers' loop (one Adam step per pair, raw inputs,
  reward-fit --schedule thesis) and "fast" = reward-fit's batched default (16 steps per epoch,
  standardised inputs) -> one PREF policy (PPO) per reward -> returns, success, EPIC to the true
  reward on the reward-learning and RL distributions, discriminator KL, saliency (seed 0) ->
  table.md with one row per (reward, mode), mean +- std over the seeds, the thesis' row beside.
  The 3 seeds of a step run at once (the thesis loop is sequential, one core per seed).
  Budget: {expert_steps} PPO steps for the expert, {steps} per PREF policy (thesis: 1M SAC steps
  for Reacher); 18 PREF policies in all. The thesis' Feeding row: --set env=hrirobust/FeedingStaticHuman-v0
  --set reward_lr=1e-3 --set reward_wd=1e-5; Itch: env=hrirobust/ItchScratchingStaticHuman-v0,
  reward_lr=1e-3, reward_wd=1e-3, expert_steps=3000000 (PPO needs 3M on the static-human itch) and
  rl_args="--set max_log_std_start=-1.5 --set max_log_std=-1.5" (docs/prefs.md).
vars:
  out: runs/causal-confusion
  env: hrirobust/Reacher-v0
  expert_steps: 1000000
  steps: 1000000
  seed: 0
  episodes: 100
  # Bradley-Terry fit (thesis: Reacher lr 1e-2 / wd 1e-4; Feeding 1e-3 / 1e-5; Itch 1e-3 / 1e-3)
  reward_lr: 1e-2
  reward_wd: 1e-4
  # extra policy-train options for the expert and every PREF policy (the same RL for GT and PREF),
  # e.g. --set "rl_args=--set max_log_std_start=-1.5 --set max_log_std=-1.5" to hold the
  # action log std, so the deterministic evaluation scores what training learned (used for Itch)
  rl_args: ""
steps:
  - name: expert
    run: hrirobust policy-train --env {env!q} --reward true --steps {expert_steps} --seed {seed} --fresh {rl_args} --out {out!q}/expert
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

  - name: reward-full-thesis
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-oracle --features full --schedule thesis --inputs raw --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-full-thesis-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [prefs-oracle]
    outs: ["{out}/reward-full-thesis-s0", "{out}/reward-full-thesis-s1", "{out}/reward-full-thesis-s2"]
  - name: reward-full-fast
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-oracle --features full --schedule batched --inputs standardised --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-full-fast-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [prefs-oracle]
    outs: ["{out}/reward-full-fast-s0", "{out}/reward-full-fast-s1", "{out}/reward-full-fast-s2"]
  - name: reward-causal-thesis
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-oracle --features causal --schedule thesis --inputs raw --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-causal-thesis-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [prefs-oracle]
    outs: ["{out}/reward-causal-thesis-s0", "{out}/reward-causal-thesis-s1", "{out}/reward-causal-thesis-s2"]
  - name: reward-causal-fast
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-oracle --features causal --schedule batched --inputs standardised --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-causal-fast-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [prefs-oracle]
    outs: ["{out}/reward-causal-fast-s0", "{out}/reward-causal-fast-s1", "{out}/reward-causal-fast-s2"]
  - name: reward-stochastic-thesis
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-stochastic --features full --schedule thesis --inputs raw --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-stochastic-thesis-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [prefs-stochastic]
    outs: ["{out}/reward-stochastic-thesis-s0", "{out}/reward-stochastic-thesis-s1", "{out}/reward-stochastic-thesis-s2"]
  - name: reward-stochastic-fast
    run: >-
      pids=""; for s in 0 1 2; do hrirobust reward-fit --prefs {out!q}/prefs-stochastic --features full --schedule batched --inputs standardised --hidden 128,64 --lr {reward_lr} --weight-decay {reward_wd} --patience 10 --max-epochs 100 --seed $s --out {out!q}/reward-stochastic-fast-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [prefs-stochastic]
    outs: ["{out}/reward-stochastic-fast-s0", "{out}/reward-stochastic-fast-s1", "{out}/reward-stochastic-fast-s2"]
  - name: pref-full-thesis
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-full-thesis-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-full-thesis-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [reward-full-thesis]
    outs: ["{out}/pref-full-thesis-s0", "{out}/pref-full-thesis-s1", "{out}/pref-full-thesis-s2"]
  - name: pref-full-fast
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-full-fast-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-full-fast-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [reward-full-fast]
    outs: ["{out}/pref-full-fast-s0", "{out}/pref-full-fast-s1", "{out}/pref-full-fast-s2"]
  - name: pref-causal-thesis
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-causal-thesis-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-causal-thesis-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [reward-causal-thesis]
    outs: ["{out}/pref-causal-thesis-s0", "{out}/pref-causal-thesis-s1", "{out}/pref-causal-thesis-s2"]
  - name: pref-causal-fast
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-causal-fast-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-causal-fast-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [reward-causal-fast]
    outs: ["{out}/pref-causal-fast-s0", "{out}/pref-causal-fast-s1", "{out}/pref-causal-fast-s2"]
  - name: pref-stochastic-thesis
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-stochastic-thesis-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-stochastic-thesis-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [reward-stochastic-thesis]
    outs: ["{out}/pref-stochastic-thesis-s0", "{out}/pref-stochastic-thesis-s1", "{out}/pref-stochastic-thesis-s2"]
  - name: pref-stochastic-fast
    run: >-
      pids=""; for s in 0 1 2; do hrirobust policy-train --env {env!q} --reward {out!q}/reward-stochastic-fast-s$s --steps {steps} --seed $s --fresh {rl_args} --out {out!q}/pref-stochastic-fast-s$s & pids="$pids $!"; done; for p in $pids; do wait $p || exit 1; done
    deps: [reward-stochastic-fast]
    outs: ["{out}/pref-stochastic-fast-s0", "{out}/pref-stochastic-fast-s1", "{out}/pref-stochastic-fast-s2"]
  - name: eval-full-thesis
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-full-thesis-s$s --trajectories {out!q}/pref-full-thesis-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/full-thesis-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-full-thesis-s$s --reward true --coverage {out!q}/prefs-oracle --coverage {out!q}/pref-full-thesis-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/full-thesis-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-full-thesis-s$s --trajectories {out!q}/prefs-oracle --trajectories {out!q}/pref-full-thesis-s$s --episodes 50 --seed {seed} --out {out!q}/eval/full-thesis-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-full-thesis-s0 --trajectories {out!q}/pref-full-thesis-s0 --episodes 1 --seed {seed} --out {out!q}/eval/full-thesis-s0-saliency
    deps: [pref-full-thesis, expert, prefs-oracle]
    outs: ["{out}/eval/full-thesis-s0-returns", "{out}/eval/full-thesis-s0-epic", "{out}/eval/full-thesis-s0-kl", "{out}/eval/full-thesis-s1-returns", "{out}/eval/full-thesis-s1-epic", "{out}/eval/full-thesis-s1-kl", "{out}/eval/full-thesis-s2-returns", "{out}/eval/full-thesis-s2-epic", "{out}/eval/full-thesis-s2-kl", "{out}/eval/full-thesis-s0-saliency"]
  - name: eval-full-fast
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-full-fast-s$s --trajectories {out!q}/pref-full-fast-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/full-fast-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-full-fast-s$s --reward true --coverage {out!q}/prefs-oracle --coverage {out!q}/pref-full-fast-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/full-fast-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-full-fast-s$s --trajectories {out!q}/prefs-oracle --trajectories {out!q}/pref-full-fast-s$s --episodes 50 --seed {seed} --out {out!q}/eval/full-fast-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-full-fast-s0 --trajectories {out!q}/pref-full-fast-s0 --episodes 1 --seed {seed} --out {out!q}/eval/full-fast-s0-saliency
    deps: [pref-full-fast, expert, prefs-oracle]
    outs: ["{out}/eval/full-fast-s0-returns", "{out}/eval/full-fast-s0-epic", "{out}/eval/full-fast-s0-kl", "{out}/eval/full-fast-s1-returns", "{out}/eval/full-fast-s1-epic", "{out}/eval/full-fast-s1-kl", "{out}/eval/full-fast-s2-returns", "{out}/eval/full-fast-s2-epic", "{out}/eval/full-fast-s2-kl", "{out}/eval/full-fast-s0-saliency"]
  - name: eval-causal-thesis
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-causal-thesis-s$s --trajectories {out!q}/pref-causal-thesis-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/causal-thesis-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-causal-thesis-s$s --reward true --coverage {out!q}/prefs-oracle --coverage {out!q}/pref-causal-thesis-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/causal-thesis-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-causal-thesis-s$s --trajectories {out!q}/prefs-oracle --trajectories {out!q}/pref-causal-thesis-s$s --episodes 50 --seed {seed} --out {out!q}/eval/causal-thesis-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-causal-thesis-s0 --trajectories {out!q}/pref-causal-thesis-s0 --episodes 1 --seed {seed} --out {out!q}/eval/causal-thesis-s0-saliency
    deps: [pref-causal-thesis, expert, prefs-oracle]
    outs: ["{out}/eval/causal-thesis-s0-returns", "{out}/eval/causal-thesis-s0-epic", "{out}/eval/causal-thesis-s0-kl", "{out}/eval/causal-thesis-s1-returns", "{out}/eval/causal-thesis-s1-epic", "{out}/eval/causal-thesis-s1-kl", "{out}/eval/causal-thesis-s2-returns", "{out}/eval/causal-thesis-s2-epic", "{out}/eval/causal-thesis-s2-kl", "{out}/eval/causal-thesis-s0-saliency"]
  - name: eval-causal-fast
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-causal-fast-s$s --trajectories {out!q}/pref-causal-fast-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/causal-fast-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-causal-fast-s$s --reward true --coverage {out!q}/prefs-oracle --coverage {out!q}/pref-causal-fast-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/causal-fast-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-causal-fast-s$s --trajectories {out!q}/prefs-oracle --trajectories {out!q}/pref-causal-fast-s$s --episodes 50 --seed {seed} --out {out!q}/eval/causal-fast-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-causal-fast-s0 --trajectories {out!q}/pref-causal-fast-s0 --episodes 1 --seed {seed} --out {out!q}/eval/causal-fast-s0-saliency
    deps: [pref-causal-fast, expert, prefs-oracle]
    outs: ["{out}/eval/causal-fast-s0-returns", "{out}/eval/causal-fast-s0-epic", "{out}/eval/causal-fast-s0-kl", "{out}/eval/causal-fast-s1-returns", "{out}/eval/causal-fast-s1-epic", "{out}/eval/causal-fast-s1-kl", "{out}/eval/causal-fast-s2-returns", "{out}/eval/causal-fast-s2-epic", "{out}/eval/causal-fast-s2-kl", "{out}/eval/causal-fast-s0-saliency"]
  - name: eval-stochastic-thesis
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-stochastic-thesis-s$s --trajectories {out!q}/pref-stochastic-thesis-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-thesis-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-stochastic-thesis-s$s --reward true --coverage {out!q}/prefs-stochastic --coverage {out!q}/pref-stochastic-thesis-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-thesis-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-stochastic-thesis-s$s --trajectories {out!q}/prefs-stochastic --trajectories {out!q}/pref-stochastic-thesis-s$s --episodes 50 --seed {seed} --out {out!q}/eval/stochastic-thesis-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-stochastic-thesis-s0 --trajectories {out!q}/pref-stochastic-thesis-s0 --episodes 1 --seed {seed} --out {out!q}/eval/stochastic-thesis-s0-saliency
    deps: [pref-stochastic-thesis, expert, prefs-stochastic]
    outs: ["{out}/eval/stochastic-thesis-s0-returns", "{out}/eval/stochastic-thesis-s0-epic", "{out}/eval/stochastic-thesis-s0-kl", "{out}/eval/stochastic-thesis-s1-returns", "{out}/eval/stochastic-thesis-s1-epic", "{out}/eval/stochastic-thesis-s1-kl", "{out}/eval/stochastic-thesis-s2-returns", "{out}/eval/stochastic-thesis-s2-epic", "{out}/eval/stochastic-thesis-s2-kl", "{out}/eval/stochastic-thesis-s0-saliency"]
  - name: eval-stochastic-fast
    run: >-
      pids=""; for s in 0 1 2; do (
      hrirobust reward-eval returns --reward {out!q}/reward-stochastic-fast-s$s --trajectories {out!q}/pref-stochastic-fast-s$s --trajectories {out!q}/expert --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-fast-s$s-returns &&
      hrirobust reward-eval epic --reward {out!q}/reward-stochastic-fast-s$s --reward true --coverage {out!q}/prefs-stochastic --coverage {out!q}/pref-stochastic-fast-s$s --episodes {episodes} --seed {seed} --out {out!q}/eval/stochastic-fast-s$s-epic &&
      hrirobust reward-eval kl --reward {out!q}/reward-stochastic-fast-s$s --trajectories {out!q}/prefs-stochastic --trajectories {out!q}/pref-stochastic-fast-s$s --episodes 50 --seed {seed} --out {out!q}/eval/stochastic-fast-s$s-kl ) & pids="$pids $!"; done;
      for p in $pids; do wait $p || exit 1; done &&
      hrirobust reward-eval saliency --reward {out!q}/reward-stochastic-fast-s0 --trajectories {out!q}/pref-stochastic-fast-s0 --episodes 1 --seed {seed} --out {out!q}/eval/stochastic-fast-s0-saliency
    deps: [pref-stochastic-fast, expert, prefs-stochastic]
    outs: ["{out}/eval/stochastic-fast-s0-returns", "{out}/eval/stochastic-fast-s0-epic", "{out}/eval/stochastic-fast-s0-kl", "{out}/eval/stochastic-fast-s1-returns", "{out}/eval/stochastic-fast-s1-epic", "{out}/eval/stochastic-fast-s1-kl", "{out}/eval/stochastic-fast-s2-returns", "{out}/eval/stochastic-fast-s2-epic", "{out}/eval/stochastic-fast-s2-kl", "{out}/eval/stochastic-fast-s0-saliency"]

  # one row per (reward, mode): mean +- std over the seeds; the thesis' row of this env beside
  - name: table
    run: hrirobust reward-table --eval {out!q}/eval --out {out!q}/table.md
    deps: [eval-full-thesis, eval-full-fast, eval-causal-thesis, eval-causal-fast, eval-stochastic-thesis, eval-stochastic-fast]
    outs: ["{out}/table.md"]
