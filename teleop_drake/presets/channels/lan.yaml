# A switched LAN at 1 kHz: 0.5 ms one-way delay, ±0.1 ms uniform jitter, no loss (docs/network.md §2).
period: 0.001
delay: {h: 0.0006, mu: 0.0, profile: !Constant {value: 0.0005}}
jitter: !Uniform {width: 0.0001}
loss: !NoLoss {}
