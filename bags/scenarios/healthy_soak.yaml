description: >
  Healthy soak: no fault on any joint, with a 1.5 kg payload and 1.5x measurement noise.
  Every window of every joint is F10; any fault a monitor reports here is a false alarm.
duration: 10.0
seed: 7
payload_kg: 1.5
noise_scale: 1.5
faults: []
