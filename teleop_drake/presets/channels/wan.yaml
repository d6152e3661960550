# A wide-area link at 1 kHz: 100 ms mean one-way delay, ±25 ms uniform jitter (netem "delay 100ms 25ms"),
# 0.1 % Bernoulli loss: the bounds of ITU-T Y.1541 QoS class 0 (docs/network.md §2).
period: 0.001
delay: {h: 0.1, mu: 0.0, profile: !Constant {value: 0.1}}
jitter: !Uniform {width: 0.025}
loss: !Bernoulli {p: 0.001}
