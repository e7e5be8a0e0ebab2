"""The torch-free base every other package builds on: cameras, errors, atomic writes,
file formats (PFM, MVSNet cam/pair, PLY) read and written side by side, image
decoding, the ONNX contract and command-line helpers. It imports no other
``pvamvs`` package."""
