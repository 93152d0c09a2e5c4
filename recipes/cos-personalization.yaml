# Personalised movie descriptions under context steering (thesis sec. 7.4, Tables 7.1/7.2):
# several movies x genres x lambdas, one generation each, and a markdown table per movie
# (rows: lambda, columns: the genre context).
#
#   hrirobust recipe run recipes/cos-personalization.yaml
#   hrirobust recipe run recipes/cos-personalization.yaml --set model=HuggingFaceTB/SmolLM2-360M-Instruct
vars:
  out: runs/cos-personalization
  model: smollm2-135m
  input: hrirobust/cos/data/personalization.jsonl
  lambdas: "-1,0,1,2,3"
  tokens: 64
  seed: 0
steps:
  - name: generate
    run: >-
      hrirobust cos-generate --model {model!q} --input {input!q} --lambda={lambdas}
      --max-new-tokens {tokens} --temperature 0.6 --top-p 0.9 --seed {seed}
      --out {out!q}/generations.jsonl --markdown {out!q}/generations.md --format json
    deps: [{input}]
    outs: [{out}/generations.jsonl, {out}/generations.md]
