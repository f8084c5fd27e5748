name_mot: mot
rotule_name: to_rotule
Lidmot: [0, 3]
Lidvmot: [0, 3]
closed_loop: [['fermeture1_A', 'fermeture1_B']]
type: ['3D']
