# torchrl CSVLogger: one csv per metric under <output dir>/csv/<run name>/scalars/.
backend: csv
