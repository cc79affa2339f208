/* empty: PULP-NN includes it unconditionally; PULPNN_USE_DMA is not defined */
