# The wan preset sent at 100 Hz (docs/network.md §2).
period: 0.01
delay: {h: 0.1, mu: 0.0, profile: !Constant {value: 0.1}}
jitter: !Uniform {width: 0.025}
loss: !Bernoulli {p: 0.001}
