name: nominal
es: ${es}
