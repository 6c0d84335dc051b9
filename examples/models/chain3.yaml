# Three 1 kg masses joined by 100 N/m springs, force on the first, position of the last measured:
# the flat benchmark (y = x3 determines everything).
name: chain3
type: spring_chain
masses: [1.0, 1.0, 1.0]
springs: [100.0, 100.0]
dampers: [0.0, 0.0]
inputs: [F]
sensors:
  - {name: p1, kind: position, mass: 1}
  - {name: p3, kind: position, mass: 3}
  - {name: a3, kind: acceleration, mass: 3}
