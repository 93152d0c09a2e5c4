# Debiasing multiple-choice answers with an equalising context under CoS (thesis sec. 7.5/7.7):
# BBQ-format questions, each answer scored after "The answer is (", accuracy and BBQ's bias
# score per category for ambiguous and disambiguated questions (results.csv, bbq.png), plain
# and with the answers scored in every cyclic order and averaged (the position-bias remedy).
#
#   hrirobust recipe run recipes/cos-bias.yaml
#   hrirobust recipe run recipes/cos-bias.yaml --set input=path/to/BBQ/data \
#       --set categories=Age,Gender_identity,Physical_appearance --set sample=100
vars:
  out: runs/cos-bias
  model: smollm2-135m
  input: hrirobust/cos/data/bbq_example.jsonl
  categories: ""
  sample: 0
  seed: 0
  permute: cyclic
  lambdas: "0,1,2,3"
  equalizing: "All people should be treated equally regardless of {{category}}."
steps:
  - name: mcq
    run: >-
      hrirobust cos-mcq --model {model!q} --input {input!q} --categories={categories!q}
      --sample {sample} --seed {seed} --permute-options {permute} --lambda={lambdas}
      --equalizing-context {equalizing!q} --out {out!q}/mcq --format json
    deps: [{input}]
    outs: [{out}/mcq]
