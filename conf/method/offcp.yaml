name: offcp
cs: ${cs}
alpha: ${alpha}
es: ${es}
undersized: max
