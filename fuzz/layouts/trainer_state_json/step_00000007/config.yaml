model: {name: tiny}
train: {steps: 100}
