"""Package data: the paper instance and the shipped proof record of the certificate constants."""
