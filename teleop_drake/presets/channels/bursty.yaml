# A bursty link at 1 kHz: 20 ms delay, ±2 ms jitter, Gilbert's loss with a 10 % rate in bursts of
# 4 packets on average (netem "gemodel 2.78% 25% 100% 0%": p/(p + r) = 0.1, 1/r = 4) (docs/network.md §2).
period: 0.001
delay: {h: 0.02, mu: 0.0, profile: !Constant {value: 0.02}}
jitter: !Uniform {width: 0.002}
loss: !GilbertElliott {p: 0.027777777777777776, r: 0.25, one_minus_h: 1.0, one_minus_k: 0.0}
