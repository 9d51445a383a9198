# train/: the training stage and the libraries it stands on.
subdir('nn')
