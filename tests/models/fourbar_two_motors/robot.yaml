closed_loop: [['coupler_end', 'pin_end']]
type: ['6d']
name_mot: ['j1', 'j3']
