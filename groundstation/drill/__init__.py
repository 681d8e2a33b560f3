"""`groundstation drill`: starts every process of a drill, hands each its credential, supervises,
records, scores truth against belief and gives the verdict."""
