"""validate with gxjax's ANTIPODAL_SHARE overridden: python share_val.py SHARE -- <validate args>"""
import sys
import gxjax._src.sample as s
s.ANTIPODAL_SHARE = float(sys.argv[1])
from experiments.validate import main
main(sys.argv[3:])
