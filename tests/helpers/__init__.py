"""What several test packages share: the smoke training configs (`configs`), ROS bags
written in the test (`bags`), controller configs (`controllers`), `control` and
`sim-cell` on the wire (`wire`), and the DDS domains each test module may use (`dds`)."""
