# The negobs pipeline. Each stage calls one `negobs` command; params come from params.yaml.
# Stage owners: keep cmd / deps / params / outs of your stage accurate.
stages:
  synth:
    cmd: negobs synth photos --out data/synthetic
    deps:
      - src/negobs/data/synth.py
    params:
      - seed
      - synth
    outs:
      - data/synthetic
