name: bad
origin: {lat: 34.25, lon: 108.95}
area_m: [0, 0, 10000, 10000]
altitude_m: 500
vehicles:
  - {id: 1, x: 500, y: 500, v_min: .nan, v_max: 50, max_turn_rate_deg_s: 10}
targets:
  - {id: 1, x: 9000, y: 9000, uavs_required: 1}
