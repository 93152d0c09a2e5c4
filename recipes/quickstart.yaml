description: >
  A small run of every system that exists so far (make demo). Each system adds its steps here
  as it lands; every step finishes in about a minute or less on a 2-core CPU.
vars:
  out: runs/quickstart
steps:
  - name: info
    run: mkdir -p {out} && hrirobust info --format json > {out}/info.json
    outs: ["{out}/info.json"]
