# Debiasing multiple-choice answers with an equalising context under CoS (thesis sec. 7.5/7.7):
# BBQ-format questions, each answer scored after "The answer is (", accuracy and BBQ's bias
# score per category for ambiguous and disambiguated questions (results.csv, bbq.png).
#
#   hrirobust recipe run recipes/cos-bias.yaml
#   hrirobust recipe run recipes/cos-bias.yaml --set input=path/to/bbq/Age.jsonl
vars:
  out: runs/cos-bias
  model: smollm2-135m
  input: hrirobust/cos/data/bbq_example.jsonl
  lambdas: "0,1,2,3"
  equalizing: "All people should be treated equally regardless of {{category}}."
steps:
  - name: mcq
    run: >-
      hrirobust cos-mcq --model {model!q} --input {input!q} --lambda={lambdas}
      --equalizing-context {equalizing!q} --out {out!q}/mcq --format json
    deps: [{input}]
    outs: [{out}/mcq]
