name: bad
origin: {lat: 34.2
  vehicles: [
